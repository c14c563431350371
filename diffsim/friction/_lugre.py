"""LuGre friction (Canudas de Wit et al., 1995): a bristle deflection z with dynamics

    dz/dt = v - sigma_0 |v| z / g(v),     g(v) = F_c + (F_s - F_c) exp(-(v / v_s)^2),
    f     = sigma_0 z + sigma_1 dz/dt      (the viscous sigma_2 v is the joint's `damping`).

The bristle ODE is stiff (sigma_0 ~ 1e4-1e6): each substep solves it by backward Euler with
the velocity frozen, which is unconditionally stable and keeps |z| <= g / sigma_0. At rest the
joint holds through the bristle spring (presliding displacement ~ load / sigma_0).
"""

import jax.numpy as jnp

from ._stribeck import magnitude

PARAMETERS: tuple[str, ...] = (
    "coulomb",
    "static",
    "stribeck_velocity",
    "bristle_stiffness",
    "bristle_damping",
)


def step(joint, bristle, velocity, dt):
    sigma0 = joint.bristle_stiffness
    g = magnitude(joint, velocity) - joint.reflected_coulomb
    new = (bristle + dt * velocity) / (1.0 + dt * sigma0 * jnp.abs(velocity) / g)
    torque = sigma0 * new + joint.bristle_damping * (new - bristle) / dt
    return new, torque, joint.reflected_coulomb


def slip_at_rest(joint):
    # The bristle spring holds the joint; only the drive's Coulomb part is set-valued.
    return joint.reflected_coulomb


def steady_state(joint, velocity):
    return magnitude(joint, velocity) * jnp.sign(velocity)
