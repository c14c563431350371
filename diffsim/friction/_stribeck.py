"""Stribeck friction: breakaway `static` at rest, decaying to `coulomb` as the speed grows.

    f(v) = [F_c + (F_s - F_c) exp(-(v / v_s)^2)] sign(v)

The magnitude is evaluated at the substep's starting velocity, so a joint at rest must exceed
`static` to break away, and one sliding fast feels `coulomb`.
"""

import jax.numpy as jnp

PARAMETERS: tuple[str, ...] = ("coulomb", "static", "stribeck_velocity")


def magnitude(joint, velocity):
    """Friction magnitude at a velocity [N m]; `static` at zero."""
    decay = jnp.exp(-jnp.square(velocity / joint.stribeck_velocity))
    return joint.coulomb + (joint.static - joint.coulomb) * decay + joint.reflected_coulomb


def step(joint, bristle, velocity, dt):
    return bristle, jnp.zeros_like(velocity), magnitude(joint, velocity)


def slip_at_rest(joint):
    # magnitude(joint, 0): exp(0) = 1, without evaluating the exponential.
    return joint.static + joint.reflected_coulomb


def steady_state(joint, velocity):
    return magnitude(joint, velocity) * jnp.sign(velocity)
