"""GAINS.json (version 1) of a tuning result: gains and baseline with units, every constraint's
margin, the performance of both, the convergence record, and the warnings."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from diffsim._files import jsonable
from diffsim.documents.gains import VERSION as GAINS_VERSION

from . import _objectives as O
from ._optimise import TunedGains


def gains_document(result: TunedGains, *, extra: Mapping[str, Any] | None = None) -> dict:
    """The GAINS.json document (version 1) of a tuning result."""
    unit = {n: O.gain_unit(n, result.kind) for n in result.gains}
    doc = {
        "version": GAINS_VERSION,
        "controller": result.structure,
        "task": result.task,
        "status": result.status,
        "binding": None
        if result.binding is None
        else {"constraint": result.binding[0], "margin": result.binding[1]},
        "objective": result.objective_name,
        "sample_rate": 1.0 / result.sample_period,
        "gains": {n: {"value": v, "unit": unit[n]} for n, v in result.gains.items()},
        "baseline": {n: {"value": v, "unit": unit[n]} for n, v in result.baseline.items()},
        "constraints": result.constraints,
        "baseline_constraints": result.baseline_constraints,
        "performance": result.performance,
        "baseline_performance": result.baseline_performance,
        "robust": result.robust,
        "optimiser": result.optimiser,
        "converged": result.optimiser["converged"],
        "warnings": list(result.warnings),
        "traces": result.traces,
    }
    doc.update(extra or {})
    return strict_document(doc)


_BOUNDLESS = ("constraints", "baseline_constraints")  # where an infinity is an answer


def strict_document(doc: Mapping[str, Any]) -> dict:
    """`doc` in JSON types with every number kept as it is, so that `write_json` refuses a NaN
    or an infinity naming its field (exit 2) where a null would hide it; except where the
    document says why: an infinite constraint figure (a loop without a gain or phase
    crossover has an infinite margin) is null beside "<field>_infinite": "+inf" or "-inf"."""
    out = {k: _infinite_as_null(v) if k in _BOUNDLESS else v for k, v in doc.items()}
    return jsonable(out, strict=True)


def _infinite_as_null(node: Any) -> Any:
    if isinstance(node, list | tuple):
        return [_infinite_as_null(v) for v in node]
    if not isinstance(node, Mapping):
        return node
    out = {}
    for key, value in node.items():
        if isinstance(value, float) and math.isinf(value):
            out[key], out[f"{key}_infinite"] = None, "+inf" if value > 0 else "-inf"
        else:
            out[key] = _infinite_as_null(value)
    return out
