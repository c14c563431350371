"""GAINS.json (version 1) of a tuning result: gains and baseline with units, every constraint's
margin, the performance of both, the convergence record, and the warnings; for the walking
task its own layout (flat names "STATE.JOINT.kp|kd|theta_d", the timing, the passive start)
and `gains_from_document` to read its gains back."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from diffsim._files import jsonable
from diffsim.documents.gains import VERSION as GAINS_VERSION

from . import _objectives as O
from ._result import TunedGains


def gains_document(result: TunedGains, *, extra: Mapping[str, Any] | None = None) -> dict:
    """The GAINS.json document (version 1) of a tuning result, any task."""
    if result.walking is not None:
        return _walking_document(result, extra)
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


TIMING = (
    "mid_stance_angle",
    "push_off_angle",
    "push_off_time",
    "swing_time",
    "touchdown_time",
    "transition_time",
)
_WALKING_UNITS = {"kp": "N m/rad", "kd": "N m s/rad", "theta_d": "rad"}


def _walking_document(result: TunedGains, extra: Mapping[str, Any] | None) -> dict:
    """A walking tuning's layout (as it has been since walking was tuned): the table gains
    as the baseline, the passive start beside them, the controller's timing."""
    from ._walking import named_gains

    w = result.walking
    doc = {
        "version": GAINS_VERSION,
        "controller": result.structure,
        "task": result.task,
        "speed": w.speed,
        "sample_rate": 1.0 / result.sample_period,
        "gains": _with_units(result.gains),
        "baseline": _with_units(result.baseline),
        # The baseline is `diffsim.leg.walking_gains`: Table IV/V plus these changes (none up
        # to 1.3 m/s), the gains `diffsim simulate --trial walking` walks.
        "baseline_adaptation": w.adaptation,
        "start": _with_units(named_gains(w.start)),
        "timing": {
            n: {"value": float(getattr(w.gains, n)), "unit": "rad" if "angle" in n else "s"}
            for n in TIMING
        },
        "constraints": result.constraints,
        "baseline_constraints": result.baseline_constraints,
        "performance": result.performance,
        "baseline_performance": result.baseline_performance,
        "start_performance": w.start_performance,
        "optimiser": result.optimiser,
    }
    doc.update(extra or {})
    return strict_document(doc)


def _with_units(gains: Mapping[str, float]) -> dict[str, dict[str, Any]]:
    return {n: {"value": v, "unit": _WALKING_UNITS[n.rsplit(".", 1)[1]]} for n, v in gains.items()}


def gains_from_document(document: Mapping[str, Any]):
    """The tuned `diffsim.leg.WalkingGains` back from a walking GAINS.json document."""
    import numpy as np

    from diffsim import leg

    from ._walking import JOINTS, STATES

    speed = float(document["speed"])
    g = document["gains"]
    kp = [[g[f"{s}.{j}.kp"]["value"] for j in JOINTS] for s in STATES]
    kd = [[g[f"{s}.{j}.kd"]["value"] for j in JOINTS] for s in STATES]
    theta = [[g[f"{s}.{j}.theta_d"]["value"] for j in JOINTS] for s in STATES[:2]]
    timing = {n: v["value"] for n, v in document["timing"].items()}
    return leg.table_gains(
        speed,
        stiffness=np.array(kp),
        damping=np.array(kd),
        equilibrium=np.array(theta),
        **timing,
    )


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
