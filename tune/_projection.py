"""Euclidean projection onto a half-space cut by a box: the passive gains the optimiser keeps."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def project_halfspace_box(x, a, c, lower, upper, iterations: int = 60):
    """Euclidean projection of x onto {a . y <= c} ∩ [lower, upper] (a >= 0), in closed form
    up to a bisection on the multiplier; returns a point that satisfies a . y <= c.

    x* = clip(x - lambda a, lower, upper) with lambda >= 0 the root of a . x*(lambda) = c
    (a monotone piecewise-linear function of lambda)."""
    inside = jnp.clip(x, lower, upper)

    def at(lam):
        return jnp.clip(x - lam * a, lower, upper)

    # At lam_max every coordinate with a > 0 is at its lower bound: the most a . y can drop.
    lam_max = jnp.max(jnp.where(a > 0, (x - lower) / jnp.where(a > 0, a, 1.0), 0.0)) + 1.0

    def bisect(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        feasible = a @ at(mid) <= c
        return jnp.where(feasible, lo, mid), jnp.where(feasible, mid, hi)

    _, hi = jax.lax.fori_loop(0, iterations, bisect, (jnp.zeros(()), lam_max))
    return jnp.where(a @ inside <= c, inside, at(hi))
