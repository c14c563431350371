"""The GAINS.json document of a walking tuning and the gains back from one."""

from __future__ import annotations

from typing import Any

import numpy as np

from diffsim import leg
from diffsim.documents.gains import VERSION as GAINS_VERSION

from ._document import strict_document
from ._walking import JOINTS, STATES, WalkingTuned


def walking_gains_document(result: WalkingTuned, *, extra: dict | None = None) -> dict:
    """The GAINS.json document (version 1) of a walking tuning: flat `gains` names
    "STATE.JOINT.kp|kd|theta_d" with units, as `tune.gains_document`'s."""

    doc = {
        "version": GAINS_VERSION,
        "controller": "walking_fsm",
        "task": "walking",
        "speed": result.speed,
        "sample_rate": 1.0 / result.sample_period,
        "gains": _named(result.gains),
        "baseline": _named(result.table),
        # The baseline is `diffsim.leg.walking_gains`: Table IV/V plus these changes (none up
        # to 1.3 m/s), the gains `diffsim simulate --trial walking` walks.
        "baseline_adaptation": result.adaptation,
        "start": _named(result.start),
        "timing": {
            n: {"value": float(getattr(result.gains, n)), "unit": "rad" if "angle" in n else "s"}
            for n in (
                "mid_stance_angle",
                "push_off_angle",
                "push_off_time",
                "swing_time",
                "touchdown_time",
                "transition_time",
            )
        },
        "constraints": result.constraints,
        "baseline_constraints": result.table_constraints,
        "performance": result.performance,
        "baseline_performance": result.table_performance,
        "start_performance": result.start_performance,
        "optimiser": result.optimiser,
    }
    doc.update(extra or {})
    return strict_document(doc)


def _named(gains: leg.WalkingGains) -> dict[str, dict[str, Any]]:
    kp, kd = np.asarray(gains.stiffness), np.asarray(gains.damping)
    theta = np.asarray(gains.equilibrium)
    out = {}
    for s, state in enumerate(STATES):
        for j, name in enumerate(JOINTS):
            out[f"{state}.{name}.kp"] = {"value": float(kp[s, j]), "unit": "N m/rad"}
            out[f"{state}.{name}.kd"] = {"value": float(kd[s, j]), "unit": "N m s/rad"}
            if s < 2:
                out[f"{state}.{name}.theta_d"] = {"value": float(theta[s, j]), "unit": "rad"}
    return out


def gains_from_document(document: dict) -> leg.WalkingGains:
    """The tuned `WalkingGains` back from a walking GAINS.json document."""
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
