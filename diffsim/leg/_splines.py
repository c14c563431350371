"""Cubic-spline gain transitions (Elery et al.: every change of K_p, K_d and theta_d goes
through a cubic spline).

A transition from the value `start` held at the switch to a `target` over `duration` [s]:

    value(t) = start + (target - start) s(tau),   tau = clip(t / duration, 0, 1),
    s(tau)   = 3 tau^2 - 2 tau^3

the cubic Hermite segment with s(0) = 0, s(1) = 1 and zero slope at both ends, so a gain is
continuous at a switch and C1 where the spline begins and ends (with a constant target).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


def smoothstep(tau: ArrayLike) -> Float[Array, ...]:
    """s(tau) = 3 tau^2 - 2 tau^3 on [0, 1], clipped to 0 below and 1 above [1]."""
    tau = jnp.clip(jnp.asarray(tau), 0.0, 1.0)
    return tau * tau * (3.0 - 2.0 * tau)


def smoothstep_slope(tau: ArrayLike) -> Float[Array, ...]:
    """ds/dtau: 6 tau (1 - tau) inside [0, 1], 0 outside [1]."""
    tau = jnp.asarray(tau)
    inside = (tau >= 0.0) & (tau <= 1.0)
    return jnp.where(inside, 6.0 * tau * (1.0 - tau), 0.0)


def blend(start, target, elapsed, duration) -> Float[Array, ...]:
    """The spline from `start` to `target` after `elapsed` of `duration` seconds."""
    return start + (target - start) * smoothstep(elapsed / duration)
