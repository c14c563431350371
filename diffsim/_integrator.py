"""The plant's fixed-step integrator: semi-implicit Euler with implicit friction, the
friction's reversals located within the step.

One substep of length h from (q, v, z), with e = u + tau_ext - offset + gravity(q) +
cogging(q) + stop(q, v) - f_smooth the torque besides the set-valued Coulomb part F_slip and
the viscous part b:

    sliding:   v_next = (J v + h (e - F_slip(v) sign v)) / (J + h b)        # implicit in b
    reversing: if that would cross zero (F_slip > 0), it does so at t0 = -J v / (e - F_slip(v) sign v),
               and the rest r = h - t0 of the step starts from rest:
               v_next = sign(r e) max(r |e| - r F_slip(0), 0) / (J + r b)   # proximal step
    q_next = q + h v_next                                                   # symplectic

This is backward Euler on the viscous and the set-valued Coulomb friction (the proximal step
of |v|): if the impulse that friction can supply, r F_slip(0), exceeds the momentum the other
torques build, the joint stops exactly, so a load below breakaway holds the joint still with
no regularising velocity and no creep. The Stribeck magnitude F_slip is taken at the
substep's starting velocity (lagged by one substep).

Why the reversal is located: applying a whole step of friction against the end velocity (the
plain proximal step) puts the friction's sign change at the step's end wherever within the
step the velocity really crossed zero. The timing error, up to h, leaves a velocity error of
up to 2 F h / J that the rest of the motion carries, and it wraps around each time a change of
the parameters moves a reversal across a step boundary: a sawtooth in the trajectory as a
function of the parameters, some 1e-4 rad on a 0.3 N m joint of 0.07 kg m^2 at h = 0.1 ms.
Least squares on such a trajectory sees a washboard of local minima a noise level apart
(fits of encoder data landed one rung off the truth, five standard deviations away). Located,
the reversal time t_k h + t0 is a smooth function of the state, and so of the parameters.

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
    model = friction.model(joint.friction)
    bristle, smooth, slip = model.step(joint, state.bristle, v, dt)
    explicit = (
        torque - joint.offset + joint.conservative_torque(q) + joint.stop_torque(q, v) - smooth
    )
    inertia, damping = joint.total_inertia, joint.total_damping
    sliding_torque = explicit - slip * jnp.sign(v)
    # A reversal needs locating only where friction is set-valued (its sign flips with v).
    reverses = (
        (slip > 0)
        & (v * sliding_torque < 0)
        & (inertia * jnp.abs(v) < dt * jnp.abs(sliding_torque))
    )
    # The reversal at t0 = -J v / S leaves r = dt - t0 = R / S of the step, R = dt S + J v
    # (R and S share a sign), to start from rest: st(r e, r F0) / (J + r b), which with r > 0
    # is st(e, F0) R / (J S + R b). Numerators and denominators are chosen first so that every
    # branch shares one division (on a GPU the step is bound by its arithmetic). A reversal's
    # dependence on v is through R; a joint at v == 0 keeps the J v term, zero in value, for
    # the gradient with respect to v.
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
