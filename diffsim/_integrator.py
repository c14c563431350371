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
    # Everywhere but where the velocity reverses within the step, the located step is the
    # plain proximal step st(J v + h e, h F_slip) / (J + h b): sliding one way it is R / (J + h b)
    # with R = h S + J v, S = e - F_slip sign v (the sign of R is that of v), and from rest
    # (v == 0) it is the proximal step with F_slip(0). The J v term is kept at v == 0, zero in
    # value, for the gradient with respect to v.
    momentum = inertia * v + dt * explicit
    slip_impulse = dt * slip
    remainder = momentum - slip_impulse * jnp.sign(v)
    # R of the opposite sign to v: the velocity crosses zero at t0 = -J v / S within the step
    # (v S < 0 and J |v| < h |S|), which matters only where friction is set-valued (F_slip > 0).
    reverses = (slip > 0) & (v * remainder < 0)
    # The rest r = h - t0 = R / S of the step starts from rest: st(r e, r F0) / (J + r b), which
    # with r > 0 is st(e, F0) R / (J S + R b), and J S + R b = R (J / h + b) - (J^2 / h) v. The
    # numerators and denominators are chosen first so that both branches share one division
    # (on a GPU the step is bound by its arithmetic).
    numerator = jnp.where(
        reverses,
        soft_threshold(explicit, model.slip_at_rest(joint)) * remainder,
        soft_threshold(momentum, slip_impulse),
    )
    denominator = jnp.where(
        reverses,
        remainder * (inertia / dt + damping) - (inertia * inertia / dt) * v,
        inertia + dt * damping,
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
