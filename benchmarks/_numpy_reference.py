"""A plain numpy loop of the benchmark's closed loop, for timing diffsim against.

The same model as `diffsim.simulate` for a horizontal Stribeck joint under `diffsim.controllers.PD`
(no velocity filter, no sensor, no drive, no stops): per controller tick T

    velocity = (q_k - q_{k-1}) / T                                # backward difference
    u        = kp (reference - q_k) + kd (reference_velocity - velocity) + torque + external

then `substeps` substeps of h = T / substeps, the semi-implicit Euler of `diffsim._integrator`
with the Stribeck magnitude taken at the substep's starting velocity and a reversal located
within the step (`substep`):

    slip   = coulomb + (static - coulomb) exp(-(v / stribeck_velocity)^2)
    e      = u - offset;  s = e - slip sign(v)
    sliding:   v_next = (J v + h s) / (J + h damping)
    reversing (v s < 0, J |v| < h |s|): t0 = -J v / s, r = h - t0,
               p = r e;  v_next = (p - clip(p, -r static, r static)) / (J + r damping)
    at rest (v = 0): as reversing with t0 = 0 and p = J v + h e
    q_next = q + h v_next

With a `gravity` term (m g l [N m], the link's weight; optional, 0 by default) the substep's
explicit torque also holds - gravity sin(q - gravity_angle), taken at the substep's starting
position as `diffsim.Joint.conservative_torque` is; with kp = kd = 0 the loop is the open-loop
playback of `torque` (`diffsim.controllers.Playback`), a free swing when `torque` is zero.

The loop body is written once against a tiny array namespace, so one code path runs both on
Python floats with `math` (batch 1: the fastest plain-Python loop) and on numpy arrays of shape
[batch] (one numpy call per operation, vectorised over the batch, looping over time in Python).
`tests/test_benchmark_references.py` checks both against diffsim to 1e-10 in float64.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

PARAMETERS = ("inertia", "damping", "coulomb", "static", "stribeck_velocity", "offset")
GRAVITY = ("gravity", "gravity_angle")  # optional; no gravity term when both are absent

SCALAR = SimpleNamespace(
    exp=math.exp,
    sin=math.sin,
    clip=lambda x, lo, hi: min(max(x, lo), hi),
    sign=lambda x: math.copysign(1.0, x) if x else 0.0,
    abs=abs,
    where=lambda c, a, b: a if c else b,
)
ARRAY = SimpleNamespace(
    exp=np.exp,
    sin=np.sin,
    clip=lambda x, lo, hi: np.minimum(np.maximum(x, lo), hi),
    sign=np.sign,
    abs=np.abs,
    where=np.where,
)


def substep(xp, v, explicit, slip, slip_at_rest, inertia, damping, h):
    """v_next of one substep of `diffsim._integrator.substep`, on floats (xp = SCALAR) or
    arrays (ARRAY): `explicit` is every torque but the set-valued `slip` (at v) and the
    viscous `damping`; `slip_at_rest` is the set-valued magnitude at v = 0."""
    sliding_torque = explicit - slip * xp.sign(v)
    reverses = (
        (slip > 0) & (v * sliding_torque < 0) & (inertia * xp.abs(v) < h * xp.abs(sliding_torque))
    )
    t0 = xp.where(reverses, -inertia * v / xp.where(reverses, sliding_torque, 1.0), 0.0)
    rest = h - t0
    momentum = xp.where(reverses, 0.0, inertia * v) + rest * explicit
    friction = rest * slip_at_rest
    from_rest = (momentum - xp.clip(momentum, -friction, friction)) / (inertia + rest * damping)
    sliding = (inertia * v + h * sliding_torque) / (inertia + h * damping)
    return xp.where(reverses | (v == 0), from_rest, sliding)


def simulate(
    params: dict,
    kp: float,
    kd: float,
    torque,
    *,
    sample_period: float,
    substeps: int = 1,
    reference=None,
    reference_velocity=None,
    external=None,
    initial_position=0.0,
    initial_velocity=0.0,
) -> dict[str, np.ndarray]:
    """Run the loop; returns position, velocity and command at the start of each tick.

    Args:
        params: the joint's `PARAMETERS` and optionally `GRAVITY` [SI units], each a float (a
            plain Python loop) or an array of shape [batch] (vectorised over the batch);
            missing `offset`, `gravity` and `gravity_angle` are 0.
        kp, kd: PD gains [N m/rad, N m s/rad].
        torque: feed-forward torque per tick [N m], shape [time].
        sample_period: controller tick T [s].
        substeps: plant substeps per tick.
        reference, reference_velocity, external: per tick [rad, rad/s, N m]; zero if None.

    Returns:
        {"position", "velocity", "command"}: arrays of shape [time] or [batch, time].
    """
    batched = any(np.ndim(params[k]) for k in params)
    xp = ARRAY if batched else SCALAR
    p = {k: _value(params.get(k, 0.0), batched) for k in PARAMETERS + GRAVITY}
    # Skipped, not multiplied by zero, when absent: the benchmark's horizontal joint pays no sine.
    weight = any(k in params for k in GRAVITY)
    per_tick = [_series(a, len(torque)) for a in (torque, reference, reference_velocity, external)]
    q = _value(initial_position, batched) + 0 * p["inertia"]
    v = _value(initial_velocity, batched) + 0 * p["inertia"]
    h = sample_period / substeps
    # Loop-invariant products, hoisted as a numpy programmer would.
    inertia, friction_gap = p["inertia"], p["static"] - p["coulomb"]
    out = {name: [] for name in ("position", "velocity", "command")}
    previous = q
    for u_ff, ref, ref_vel, ext in zip(*per_tick, strict=True):
        velocity = (q - previous) / sample_period
        previous = q
        command = kp * (ref - q) + kd * (ref_vel - velocity) + u_ff
        out["position"].append(q)
        out["velocity"].append(v)
        out["command"].append(command)
        explicit = command + ext - p["offset"]
        for _ in range(substeps):
            ratio = v / p["stribeck_velocity"]
            slip = p["coulomb"] + friction_gap * xp.exp(-(ratio * ratio))
            load = explicit - p["gravity"] * xp.sin(q - p["gravity_angle"]) if weight else explicit
            v = substep(xp, v, load, slip, p["static"], inertia, p["damping"], h)
            q = q + h * v
    return {k: np.stack(a, axis=-1) for k, a in out.items()}


def _value(x, batched: bool):
    return np.asarray(x, dtype=float) if batched else float(x)


def _series(a, n: int) -> list[float]:
    return [0.0] * n if a is None else np.asarray(a, dtype=float).tolist()
