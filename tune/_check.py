"""check_gains: passivity and coupled stability of given PD gains on a joint, in one answer.

This is what `diffsim passivity` prints; it is also the report's table. The maths is
`SampledLoop`'s, as in the tuner and the region plot.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import diffsim

from ._loop import SampledLoop
from ._options import HUMAN_STIFFNESS
from ._passivity import is_passive


def delay_samples(joint: diffsim.Joint, sample_period: float, delay: float = 0.0) -> int:
    """The joint's drive delay plus an extra input delay [s], in whole controller samples;
    `InputError` naming 'delay' if the extra delay is not a whole number of samples."""
    return SampledLoop.from_joint(joint, sample_period, delay=delay).delay_samples


def check_gains(
    joint: diffsim.Joint,
    sample_period: float,
    *,
    kp: float | None = None,
    kd: float = 0.0,
    delay: float = 0.0,
    human_stiffness: Sequence[float] = HUMAN_STIFFNESS,
    human_damping: float = 0.0,
    quantisation: float | None = None,
) -> dict[str, Any]:
    """Passivity limits and verdict, and per human stiffness the stability limit and margins.

    Args:
        joint: the plant (its total inertia and viscous damping are used; the Coulomb
            friction only for the quantisation bound).
        sample_period: T [s]; delay: extra input delay [s], a whole number of samples.
        kp [N m/rad], kd [N m s/rad]: the gains to judge; without kp, limits only.
        human_stiffness: K_h [N m/rad]; human_damping: B_h [N m s/rad].
        quantisation: encoder step Delta [rad] for K_p <= 2 f_c / Delta.

    Returns:
        {"passive", "stable" (None without kp), "kp_limit_passive", "passivity_margin",
         "kp_limit_stable": {K_h: ...}, "margins": {K_h: {...}}, and the inputs used}.
    """
    loop = SampledLoop.from_joint(joint, sample_period, delay=delay, human_damping=human_damping)
    coulomb = float(joint.coulomb + joint.reflected_coulomb)
    limit = float(loop.passivity_limit(kd, quantisation=quantisation, coulomb=coulomb))
    answer: dict[str, Any] = {
        "passive": None,
        "stable": None,
        "kp_limit_passive": limit,
        "kd": kd,
        "kp": kp,
        "damping": float(loop.damping),
        "inertia": float(loop.inertia),
        "sample_period": sample_period,
        "delay_samples": loop.delay_samples,
        "human_damping": human_damping,
        "quantisation": quantisation,
        "kp_limit_stable": {},
        "margins": {},
    }
    for kh in human_stiffness:
        key = f"{kh:g}"
        k_stable = float(loop.stability_limit(kd, kh))
        answer["kp_limit_stable"][key] = k_stable if math.isfinite(k_stable) else None
        if kp is not None:
            answer["margins"][key] = loop.margins(kp, kd, kh)
    if kp is not None:
        answer["passive"] = is_passive(
            kp,
            kd,
            float(loop.damping),
            sample_period,
            delay_samples=loop.delay_samples,
            quantisation=quantisation,
            coulomb=coulomb,
        )
        answer["passivity_margin"] = float(loop.passivity_margin(kp, kd))
        answer["stable"] = all(m["spectral_radius"] < 1 for m in answer["margins"].values())
    return answer
