"""The leg's MJX model, cached, and the dtype promotion MJX needs."""

from __future__ import annotations

import functools

import jax

from . import _model
from ._mjx import mjx

CONVERGED_ITERATIONS = 4  # constraint solver iterations of walking trials (8: same strides)


@functools.lru_cache(maxsize=8)
def leg_mjx_model(
    timestep: float = 1e-3, friction_coefficient: float = 1.0, iterations: int = 1
) -> mjx.Model:
    """The MJX model of the leg (cached per timestep [s], ground friction [1] and constraint
    solver iterations: 1 is reverse-differentiable, `CONVERGED_ITERATIONS` converges the
    contact; see `diffsim.leg.leg_mjcf`).

    Built as concrete arrays even when first asked for under a trace, so the cache never
    holds a tracer."""
    with jax.ensure_compile_time_eval(), mjx_promotion():
        model = _model.leg_model(
            timestep=timestep, friction=friction_coefficient, iterations=iterations
        )
        return mjx.put_model(model)


def mjx_promotion():
    """MJX mixes dtypes (bool masks with floats); under a caller's strict promotion (the
    tests') it needs the standard rules, locally (no global setting is changed)."""
    return jax.numpy_dtype_promotion("standard")
