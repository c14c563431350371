"""Viscous friction only: b dq, handled by the integrator through `Joint.total_damping`."""

import jax.numpy as jnp

PARAMETERS: tuple[str, ...] = ()


def step(joint, bristle, velocity, dt):
    return bristle, jnp.zeros_like(velocity), joint.reflected_coulomb


def slip_at_rest(joint):
    return joint.reflected_coulomb


def steady_state(joint, velocity):
    return joint.reflected_coulomb * jnp.sign(velocity)
