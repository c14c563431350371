"""check_gains: passivity and coupled stability of given PD gains on a joint, in one answer.

This is what `diffsim passivity` prints; it is also the report's table.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import diffsim

from ._passivity import is_passive, passivity_limit, passivity_margin
from ._stability import margins, stability_limit


def delay_samples(joint: diffsim.Joint, sample_period: float, delay: float = 0.0) -> int:
    """The joint's drive delay plus an extra input delay [s], in whole controller samples;
    `InputError` if the extra delay is not a whole number of samples."""
    extra = delay / sample_period
    if delay < 0 or abs(extra - round(extra)) > 1e-6:
        raise diffsim.InputError(
            f"delay {delay} s is not a whole number of sample periods ({sample_period} s)",
            parameter="delay",
        )
    return joint.drive.delay + int(round(extra))


def check_gains(
    joint: diffsim.Joint,
    sample_period: float,
    *,
    kp: float | None = None,
    kd: float = 0.0,
    delay: float = 0.0,
    human_stiffness: Sequence[float] = (100.0, 1000.0, 10000.0),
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
    d = delay_samples(joint, sample_period, delay)
    total_delay = d * sample_period
    b = float(joint.total_damping)
    inertia = float(joint.total_inertia)
    coulomb = float(joint.coulomb + joint.reflected_coulomb)
    limit = float(
        passivity_limit(
            b, sample_period, kd, delay=total_delay, quantisation=quantisation, coulomb=coulomb
        )
    )
    answer: dict[str, Any] = {
        "passive": None,
        "stable": None,
        "kp_limit_passive": limit,
        "kd": kd,
        "kp": kp,
        "damping": b,
        "inertia": inertia,
        "sample_period": sample_period,
        "delay_samples": d,
        "human_damping": human_damping,
        "quantisation": quantisation,
        "kp_limit_stable": {},
        "margins": {},
    }
    for kh in human_stiffness:
        key = f"{kh:g}"
        k_stable = float(
            stability_limit(
                kd,
                inertia,
                b,
                sample_period,
                human_stiffness=kh,
                human_damping=human_damping,
                delay_samples=d,
            )
        )
        answer["kp_limit_stable"][key] = k_stable if math.isfinite(k_stable) else None
        if kp is not None:
            answer["margins"][key] = margins(
                kp,
                kd,
                inertia,
                b,
                sample_period,
                human_stiffness=kh,
                human_damping=human_damping,
                delay_samples=d,
            )
    if kp is not None:
        answer["passive"] = is_passive(
            kp, kd, b, sample_period, delay_samples=d, quantisation=quantisation, coulomb=coulomb
        )
        answer["passivity_margin"] = float(
            passivity_margin(kp, kd, b, sample_period, delay=total_delay)
        )
        answer["stable"] = all(m["spectral_radius"] < 1 for m in answer["margins"].values())
    return answer
