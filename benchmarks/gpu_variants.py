"""Substeps to time beside `diffsim._integrator.substep` on the same card (`gpu.py --variant`).

Not diffsim models; baselines for what locating the friction reversal costs:

- `plain`: the step before c052391, a whole step of Coulomb friction against the end
  velocity (no located reversal): its trajectories are a sawtooth in the parameters (see
  `diffsim._integrator`).
- `previous`: the located reversal as of 1ecfa0e (one division; the reversal found by three
  tests on S = e - F sign v; the joint at rest a third branch), the same results as today's
  to rounding.

`located` is the library's step. All share its signature, `(joint, state, torque, dt)`.
"""

from __future__ import annotations

import jax.numpy as jnp

from diffsim import friction
from diffsim._integrator import JointState, soft_threshold, substep


def _explicit(joint, state, torque, dt):
    q, v = state.position, state.velocity
    model = friction.model(joint.friction)
    bristle, smooth, slip = model.step(joint, state.bristle, v, dt)
    explicit = (
        torque - joint.offset + joint.conservative_torque(q) + joint.stop_torque(q, v) - smooth
    )
    return model, bristle, slip, explicit


def plain_substep(joint, state, torque, dt):
    _, bristle, slip, explicit = _explicit(joint, state, torque, dt)
    momentum = soft_threshold(joint.total_inertia * state.velocity + dt * explicit, dt * slip)
    v_next = momentum / (joint.total_inertia + dt * joint.total_damping)
    return JointState(state.position + dt * v_next, v_next, bristle)


def previous_substep(joint, state, torque, dt):
    model, bristle, slip, explicit = _explicit(joint, state, torque, dt)
    v = state.velocity
    inertia, damping = joint.total_inertia, joint.total_damping
    sliding_torque = explicit - slip * jnp.sign(v)
    reverses = (
        (slip > 0)
        & (v * sliding_torque < 0)
        & (inertia * jnp.abs(v) < dt * jnp.abs(sliding_torque))
    )
    remainder = dt * sliding_torque + inertia * v
    slip_at_rest = model.slip_at_rest(joint)
    at_rest = soft_threshold(inertia * v + dt * explicit, dt * slip_at_rest)
    numerator = jnp.where(
        reverses,
        soft_threshold(explicit, slip_at_rest) * remainder,
        jnp.where(v == 0, at_rest, remainder),
    )
    denominator = jnp.where(
        reverses, inertia * sliding_torque + remainder * damping, inertia + dt * damping
    )
    v_next = numerator / denominator
    return JointState(state.position + dt * v_next, v_next, bristle)


VARIANTS = {"located": substep, "previous": previous_substep, "plain": plain_substep}


def use(name: str) -> None:
    """Make `diffsim.simulate` step with the named variant (for the rest of the process)."""
    import diffsim._simulate as simulate_module

    simulate_module.substep = VARIANTS[name]
