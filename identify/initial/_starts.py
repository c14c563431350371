"""Where a fit starts: equation-error estimates made physical, a user's guesses over them, and
the optimum of a nested (simpler) friction model."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from diffsim import InputError

from .._data import local_states, noise_scale
from .._parameters import Parameterisation, check_values
from ._equation_error import default_cutoff, equation_error, speed_noise

# A model that contains another starts from that one's optimum too (Stribeck is Coulomb at
# static = coulomb, Coulomb is viscous at coulomb = 0), when that one was fitted first
# (friction="auto" fits them in this order): it then ends no worse than the simpler model.
# LuGre's steady state is the Stribeck curve: from Stribeck's optimum it starts on the right
# curve (its bristles make it no exact nest, so it may still end above Stribeck's cost), where
# from its own start it ran four restarts to the iteration limit on a chirp.
NESTS = {"coulomb": "viscous", "stribeck": "coulomb", "lugre": "stribeck"}
DIP = 1.1  # static / coulomb of the nested start (at 1 stribeck_velocity would be inert)


def check_start(start: Mapping[str, float], fix: Mapping[str, float]) -> None:
    """`InputError` naming the parameter for a start no joint can have, or a fixed one."""
    for name, value in start.items():
        if name in fix:
            raise InputError(
                f"start {name}={value:g}: {name} is fixed (at {fix[name]:g})", parameter="start"
            )
    check_values(start, "start")  # the same rules as a fixed value


def start_values(model, names, data, fixed, cutoff, given=None) -> dict[str, float]:
    """Equation-error estimates, made physical where least squares strays, then the `given`
    values (a user's starting guesses) over them."""
    given = {n: v for n, v in (given or {}).items() if n in names}
    free = [n for n in names if n not in fixed]
    # Rows where the joint may stick (filtered speed within 3 sigma of its noise) tell
    # nothing of F sign(dq) and drag the friction estimates: leave them out of the start.
    slow = max(
        3 * speed_noise(noise_scale(t.position, t.sample_period), t.sample_period,
                        cutoff or default_cutoff(t.sample_period))
        for t in data
    )  # fmt: skip
    ee = equation_error(data, friction=model, free=free, fixed=fixed, cutoff=cutoff, min_speed=slow)
    start = {n: v for n, v in ee.values.items() if n in names}
    start.update(given)
    speed = max(
        float(np.percentile(np.abs(np.gradient(t.position)), 90)) / t.sample_period for t in data
    )
    if "inertia" not in given:
        start["inertia"] = _inertia(start.get("inertia", 0.0), data)
    scale = max(abs(start.get("damping", 0.0)) * speed, 1e-3 * start["inertia"] * speed)
    for n in ("damping", "coulomb"):
        if n in names and n not in given:
            start[n] = max(start.get(n, 0.0), 1e-2 * scale)
    if "static" in names and "static" not in given:
        # static = coulomb would make stribeck_velocity inert (a zero Jacobian column):
        # start with a visible Stribeck dip.
        start["static"] = max(start.get("static", 0.0), 1.25 * start["coulomb"])
    if "stribeck_velocity" in names:
        start.setdefault("stribeck_velocity", 0.1 * speed)
    if model == "lugre":
        noise = min(noise_scale(t.position, t.sample_period) for t in data)
        start.setdefault("bristle_stiffness", start["static"] / (10 * noise))
        start.setdefault(
            "bristle_damping", 1e-3 * math.sqrt(start["bristle_stiffness"] * start["inertia"])
        )
    start.setdefault("offset", 0.0)
    if "gravity" in names:
        if "gravity" not in given:
            start["gravity"] = max(start.get("gravity", 0.0), 1e-3 * scale)
        start.setdefault("gravity_angle", 0.0)
    start.update(fixed)
    return start


def _inertia(estimate: float, data) -> float:
    """The equation-error inertia, or where the data do not carry it (its inertial torque
    under a millionth of the recorded torque: a constant torque balanced by the offset, a
    degenerate 1e-17 that the output error then keeps) the inertia that would take all the
    torque, RMS(u) / RMS(q''): a physical order of magnitude. 1 without a torque (fixed)."""
    forced = [t for t in data if t.torque is not None]
    if not forced:
        return estimate if estimate > 0 else 1.0
    torque = max(float(np.sqrt(np.mean(np.square(t.torque)))) for t in forced)
    acceleration = max(
        float(np.sqrt(np.mean(np.square(np.gradient(local_states(t.position, t.sample_period)[1],
                                                    t.sample_period)))))
        for t in forced
    )  # fmt: skip
    if not (torque > 0 and acceleration > 0):
        return estimate if estimate > 0 else 1.0
    plausible = torque / acceleration
    return estimate if estimate > 1e-6 * plausible else plausible


def nested_start(
    param: Parameterisation,
    start: Mapping[str, float],
    nested_values: Mapping[str, float],
    nuisance: np.ndarray,
    dip: float = DIP,
) -> np.ndarray:
    """x at the optimum of a nested model: its shared values and nuisance, the richer model's
    extra terms where they make it (nearly) the nested one: zero Coulomb; static = `dip` x
    coulomb (1: exactly the Coulomb model, where stribeck_velocity is inert)."""
    values = dict(start)
    values.update({n: v for n, v in nested_values.items() if n in values})
    if "coulomb" in param.free and "coulomb" not in nested_values:
        values["coulomb"] = 0.0  # softplus: the floor, a tiny positive value
    if "static" in param.free and "static" not in nested_values and "coulomb" in values:
        values["static"] = dip * values["coulomb"]
    return np.concatenate([param.internal(values), nuisance])
