"""The plant's fixed-step integrator: semi-implicit Euler with implicit friction.

One substep of length h from (q, v, z):

    p      = J v + h [u + tau_ext - offset + gravity(q) + cogging(q) + stop(q, v) - f_smooth]
    p      = sign(p) max(|p| - h F_slip(v), 0)          # set-valued Coulomb part, implicit
    v_next = p / (J + h b)                              # viscous part, implicit
    q_next = q + h v_next                               # symplectic position update

This is backward Euler on the viscous and the set-valued Coulomb friction (the proximal step
of |v|): if the impulse that friction can supply in one step, h F_slip, exceeds the momentum
the other torques would build, the joint stops exactly, so a load below breakaway holds the
joint still with no regularising velocity and no creep. The Stribeck magnitude F_slip is
taken at the substep's starting velocity (lagged by one substep).

What it costs: first order in h (the position update is symplectic, so with no damping the
energy error stays bounded and shrinks like h); gradients are finite everywhere (the
threshold is piecewise linear) but are zero with respect to friction while the joint sticks,
and jump at breakaway. Stiff explicit terms (hard stops, LuGre bristle damping) need
h < 2 sqrt(J / k_stop).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from . import friction
from ._joint import Joint

Scalar = Float[Array, ""]


class JointState(eqx.Module):
    """Plant state: position [rad or m], velocity [rad/s or m/s], LuGre bristle z [rad or m]."""

    position: Scalar
    velocity: Scalar
    bristle: Scalar


def soft_threshold(x: Scalar, threshold: Scalar) -> Scalar:
    """sign(x) max(|x| - threshold, 0); gradient 0 or 1, never NaN."""
    return x - jnp.clip(x, -threshold, threshold)


def substep(joint: Joint, state: JointState, torque: Scalar, dt: float) -> JointState:
    """Advance the joint by `dt` [s] under a constant applied torque [N m or N].

    `torque` is everything applied from outside: the actuator after saturation plus any
    external (human, load) torque.
    """
    q, v = state.position, state.velocity
    bristle, smooth, slip = friction.model(joint.friction).step(joint, state.bristle, v, dt)
    explicit = (
        torque - joint.offset + joint.conservative_torque(q) + joint.stop_torque(q, v) - smooth
    )
    momentum = soft_threshold(joint.total_inertia * v + dt * explicit, dt * slip)
    v_next = momentum / (joint.total_inertia + dt * joint.total_damping)
    return JointState(q + dt * v_next, v_next, bristle)


def acceleration(joint: Joint, state: JointState, torque: Scalar) -> Scalar:
    """Continuous-time acceleration while sliding (sign(v) friction) [rad/s^2 or m/s^2].

    For references (scipy's solve_ivp) and the inverse model; the integrator does not use it.
    """
    q, v = state.position, state.velocity
    model = friction.model(joint.friction)
    f = model.steady_state(joint, v)
    net = (
        torque
        - joint.offset
        + joint.conservative_torque(q)
        + joint.stop_torque(q, v)
        - f
        - joint.total_damping * v
    )
    return net / joint.total_inertia
