"""Coulomb friction: a constant magnitude opposing motion, and holding at rest up to it."""

import jax.numpy as jnp

PARAMETERS: tuple[str, ...] = ("coulomb",)


def _magnitude(joint):
    return joint.coulomb + joint.reflected_coulomb


def step(joint, bristle, velocity, dt):
    return bristle, jnp.zeros_like(velocity), _magnitude(joint)


def slip_at_rest(joint):
    return _magnitude(joint)


def steady_state(joint, velocity):
    return _magnitude(joint) * jnp.sign(velocity)
