"""The robust (HAC) covariance: equal to Gauss-Newton for white residuals, inflated by the
AR(1) factor (1 + rho) / (1 - rho) for autocorrelated ones (the variance of a mean)."""

import jax.numpy as jnp
import numpy as np
import pytest

from identify.lsq import _covariance
from identify.lsq._shooting import TrialBlocks


def _mean_fit(noise: np.ndarray):
    """y = theta + noise fitted by least squares, laid out as one shooting segment."""
    t = noise.size
    rows = np.ones((1, t + 2, 6))
    rows[:, t:] = 0.0  # the segment's two (empty) continuity gaps
    rows[:, :, 1:] = 0.0
    residuals = np.concatenate([noise - noise.mean(), np.zeros(2)])[None]
    columns = np.array([[0, 1, 1, 1, 1, 1]])  # column 0 is theta; the rest point nowhere (n = 1)
    blocks = TrialBlocks(
        jnp.zeros((1, t)), jnp.asarray(residuals), jnp.asarray(rows), jnp.asarray(columns)
    )
    hessian = np.array([[float(t)]])
    cost = 0.5 * float(np.sum(residuals**2))
    return hessian, cost, blocks


def test_white_residuals_give_the_gauss_newton_variance():
    noise = np.random.default_rng(0).standard_normal(20_000)
    hessian, cost, blocks = _mean_fit(noise)
    plain = _covariance.gauss_newton(hessian, cost, noise.size - 1)
    robust, (lags,) = _covariance.robust(hessian, (blocks,), 1)
    assert robust[0, 0] == pytest.approx(plain[0, 0], rel=0.15)
    assert lags < 50


@pytest.mark.parametrize("rho", [0.9, 0.98])
def test_ar1_residuals_inflate_the_variance_of_the_mean(rho):
    rng = np.random.default_rng(1)
    t = 200_000
    e = rng.standard_normal(t) * np.sqrt(1 - rho**2)
    noise = np.empty(t)
    noise[0] = rng.standard_normal()
    for i in range(1, t):
        noise[i] = rho * noise[i - 1] + e[i]
    hessian, cost, blocks = _mean_fit(noise)
    plain = _covariance.gauss_newton(hessian, cost, t - 1)
    robust, _ = _covariance.robust(hessian, (blocks,), 1)
    # var(mean) of an AR(1) of unit variance: (1 + rho) / (1 - rho) / t.
    assert robust[0, 0] == pytest.approx((1 + rho) / (1 - rho) / t, rel=0.25)
    assert robust[0, 0] / plain[0, 0] == pytest.approx((1 + rho) / (1 - rho), rel=0.25)
