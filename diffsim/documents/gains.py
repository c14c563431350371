"""GAINS: the JSON that `diffsim tune` writes and `diffsim report --gains` reads.

    {"version": 1, "controller": "pd", "task": ..., "sample_rate": 1000.0,
     "gains": {"kp": {"value": 20.0, "unit": "N m/rad"}, ...},
     "baseline": {...}, "constraints": {...}, "performance": {...}, ...}

Built by `tune.gains_document` from a tuning result of any task (walking: flat names
"STATE.JOINT.kp|kd|theta_d"). Every gain is an object with a finite
number "value" and its "unit".
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from .._errors import InputError
from .._files import read_json

VERSION = 1


def _schema():
    from .._units import MAX_SAMPLE_RATE
    from ._schema import ANY, MapOf, Maybe, Number, Obj, String

    gain = Obj({"value": Number(), "unit": String()}, ("value",))
    return Obj(
        {
            "version": Number(),
            "controller": String(),
            "task": String(),
            "sample_rate": Number(1e-3, MAX_SAMPLE_RATE),
            "baseline": MapOf(gain),
            "constraints": MapOf(ANY),
            # metric -> value (dict[str, float] in tune; null where a metric was undefined)
            "performance": MapOf(Maybe(Number())),
            "baseline_performance": MapOf(Maybe(Number())),
        }
    )


def check_gains(document: Any, *, path=None) -> dict:
    """`document` if each gain is an object with a finite number "value" and the rest fits
    the schema of what a report reads; `InputError` naming the file and the field otherwise."""
    from ._schema import check

    section = document.get("gains", {})
    if not isinstance(section, dict):
        raise InputError(f"'gains' must be an object, got {section!r}", path=path)
    for name, entry in section.items():
        value = entry.get("value") if isinstance(entry, dict) else None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"gain {name!r} must be an object with a number 'value'", path=path)
        if not math.isfinite(value):
            raise InputError(f"gain {name!r}: value {value} is not finite", path=path)
    return check(document, _schema(), path=path)


def read_gains(path: str | os.PathLike) -> dict:
    """Read and check a GAINS.json; `InputError` names the file and what is wrong."""
    return check_gains(read_json(path, "gains"), path=Path(path))
