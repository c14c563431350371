"""Posterior predictive: the trials simulated from posterior draws, as quantile bands.

Each draw theta = [x, z, u] is a parameter set, its nuisance terms (segment starts, offsets) and
its noise scales; every draw's trials are simulated in one batched call (`vmap` over draws of
`diffsim.simulate`, through the output-error layout), giving

- the model band: quantiles of the simulated position over draws (parameter uncertainty);
- the predictive band: the same with each draw's measurement noise added (what a new
  recording would show), Gaussian or Student-t as the likelihood says.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._traces import MAX_POINTS, stride
from ..lsq._output_error import joint_of, simulate_problem
from ._log_posterior import LogPosterior

QUANTILES = (0.05, 0.5, 0.95)


def _unsegment(rows, n: int):
    """[..., segments, ticks + 1] overlapping rows back to [..., time]."""
    flat = jnp.concatenate(
        [rows[..., :-1].reshape(*rows.shape[:-2], -1), rows[..., -1, -1:]], axis=-1
    )
    return flat[..., :n]


@eqx.filter_jit
def _simulate_draws(posterior: LogPosterior, thetas, lengths: tuple[int, ...]):
    model = posterior.residuals
    layout = model.layout

    def one(theta):
        x, z, _ = posterior.split(theta)
        joint = joint_of(posterior.param.physical(x), layout)
        out, start = [], 0
        for problem, size, n in zip(model.problems, layout.sizes, lengths, strict=True):
            trajectory, nuisance = simulate_problem(
                joint, z[start : start + size], problem, layout.substeps
            )
            out.append(_unsegment(trajectory.position, n) + nuisance["position_offset"])
            start += size
        return out

    return jax.vmap(one)(thetas)


def simulate_draws(
    posterior: LogPosterior, thetas: np.ndarray, lengths: Sequence[int], *, chunk: int = 64
) -> list[np.ndarray]:
    """Each trial's simulated position [draws, time] for the draws `thetas` [draws, theta]."""
    parts = []
    for start in range(0, len(thetas), chunk):
        block = jnp.asarray(thetas[start : start + chunk])
        parts.append([np.asarray(p) for p in _simulate_draws(posterior, block, tuple(lengths))])
    return [np.concatenate([p[i] for p in parts]) for i in range(len(lengths))]


def _noise(posterior: LogPosterior, sigma: np.ndarray, shape, rng: np.random.Generator):
    if posterior.noise_family == "student-t":
        return sigma[:, None] * rng.standard_t(posterior.dof, size=shape)
    return sigma[:, None] * rng.standard_normal(shape)


def predictive_bands(
    posterior: LogPosterior,
    thetas: np.ndarray,
    *,
    names: Sequence[str],
    lengths: Sequence[int],
    sample_periods: Sequence[float],
    rng: np.random.Generator,
    max_points: int = MAX_POINTS,
) -> dict[str, dict]:
    """Per trial: {"time", "q05", "q50", "q95" (model), "predictive_q05", "predictive_q95"},
    decimated to at most `max_points` samples (JSON-able lists)."""
    positions = simulate_draws(posterior, thetas, lengths)
    sigma = np.exp(np.asarray(thetas)[:, -posterior.channels :]) * np.asarray(posterior.noise)
    bands = {}
    for c, (name, q, period) in enumerate(zip(names, positions, sample_periods, strict=True)):
        k = stride(q.shape[1], max_points)
        q = q[:, ::k]
        model = np.quantile(q, QUANTILES, axis=0)
        noisy = q + _noise(posterior, sigma[:, c], q.shape, rng)
        predictive = np.quantile(noisy, (QUANTILES[0], QUANTILES[-1]), axis=0)
        bands[name] = {
            "time": (np.arange(q.shape[1]) * k * period).tolist(),
            "q05": model[0].tolist(),
            "q50": model[1].tolist(),
            "q95": model[2].tolist(),
            "predictive_q05": predictive[0].tolist(),
            "predictive_q95": predictive[1].tolist(),
            "draws": int(q.shape[0]),
            "stride": k,
        }
    return bands
