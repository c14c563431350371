"""Covariances of the least-squares estimate: Gauss-Newton, and one robust to correlated noise.

Gauss-Newton, sigma^2 (J^T J)^-1 with sigma^2 = r^T r / dof, assumes white residuals. Encoder
quantisation is not white: while the joint moves slowly the rounding error stays the same for
hundreds of samples, and model error is smooth in time, so the Gauss-Newton intervals come out
far too narrow (0.01 % where the estimates scatter by 0.3 %).

The robust covariance is the sandwich H^-1 Omega H^-1 with a heteroscedasticity and
autocorrelation consistent (HAC) Omega (Newey and West, 1987; Andrews, 1991). Written with the
influence of each residual on the parameters, u_i = [H^-1 J^T]_{:, i} r_i [free], it is

    cov = sum_l w(l / M) sum_i u_i u_{i+l}^T,

summed over the lags l within each trial (trials are independent) in time order, with the
Parzen kernel w (positive semi-definite; flat near 0, so long correlations are kept whole)
and a bandwidth M chosen per trial from the data: M = 2 m, with m the smallest window with
m >= 5 tau(m), tau(m) = 1 + 2 sum_{l <= m} rho(l) the integrated autocorrelation time of the
most correlated influence series (Sokal's automatic window, as emcee's). For white residuals
it equals the Gauss-Newton covariance up to the noise of the estimate.
"""

from __future__ import annotations

import math

import numpy as np

from . import _shooting

_SOKAL = 5.0


def gauss_newton(hessian: np.ndarray, cost: float, dof: int) -> np.ndarray:
    """sigma^2 (J^T J)^+ [n, n], sigma^2 = 2 cost / dof."""
    return (2 * cost / max(dof, 1)) * np.linalg.pinv(hessian)


def _parzen(x: np.ndarray) -> np.ndarray:
    x = np.abs(x)
    return np.where(x <= 0.5, 1 - 6 * x**2 + 6 * x**3, np.where(x <= 1, 2 * (1 - x) ** 3, 0.0))


def _cross_correlations(u: np.ndarray, lags: int) -> np.ndarray:
    """Gamma_l = sum_i u_i u_{i+l}^T for l = 0..lags [lags + 1, k, k], by FFT."""
    t = u.shape[0]
    size = 1 << math.ceil(math.log2(2 * t))
    f = np.fft.rfft(u, size, axis=0)
    full = np.fft.irfft(np.conj(f)[:, :, None] * f[:, None, :], size, axis=0)
    return full[: lags + 1]


def _window(u: np.ndarray) -> int:
    """Sokal's automatic window of the most correlated column of u [time, k]."""
    t = u.shape[0]
    gamma = _cross_correlations(u, t - 1)
    diagonal = np.einsum("lkk->lk", gamma)
    scale = np.where(diagonal[0] > 0, diagonal[0], 1.0)
    rho = diagonal / scale
    tau = 2 * np.cumsum(rho, axis=0) - 1  # tau(m) = 1 + 2 sum_{1..m} rho
    m = np.arange(t)[:, None]
    ok = m >= _SOKAL * tau
    first = np.where(ok.any(axis=0), ok.argmax(axis=0), t - 1)
    return int(first.max())


def influence(b: np.ndarray, blocks: _shooting.TrialBlocks, n: int):
    """Each residual's influence on the free parameters, in time order [time, k], and that of
    the continuity gaps [gaps, k]: b = [H^+]_{free, :} [k, n]."""
    dense, r = _shooting.dense_rows(blocks, n)
    u = np.einsum("srn,kn->srk", dense, b) * r[..., None]
    s, rows, _ = u.shape
    samples = rows - 2  # ticks + 1; then the two gaps
    ticks = samples - 1
    series = np.concatenate([u[:, :ticks].reshape(-1, u.shape[-1]), u[-1, ticks : ticks + 1]])
    return series, u[:, samples:].reshape(-1, u.shape[-1])


def robust(
    hessian: np.ndarray, blocks, free: int, inverse: np.ndarray | None = None
) -> tuple[np.ndarray, list[int]]:
    """The HAC sandwich covariance of the first `free` coordinates [free, free], and the
    bandwidth (lags) used for each trial; `inverse` replaces the pseudo-inverse of `hessian`."""
    n = hessian.shape[0]
    b = (np.linalg.pinv(hessian) if inverse is None else inverse)[:free]
    cov = np.zeros((free, free))
    bandwidths = []
    for trial in blocks:
        series, gaps = influence(b, trial, n)
        lags = min(2 * _window(series), series.shape[0] - 1)
        gamma = _cross_correlations(series, lags)
        w = _parzen(np.arange(lags + 1) / (lags + 1))
        omega = gamma[0] + np.einsum("l,lij->ij", w[1:], gamma[1:] + gamma[1:].transpose(0, 2, 1))
        cov += omega + gaps.T @ gaps
        bandwidths.append(lags)
    return 0.5 * (cov + cov.T), bandwidths


def segment_jackknife(hessian: np.ndarray, blocks, free: int) -> tuple[np.ndarray, int]:
    """The delete-one-segment jackknife covariance of the first `free` coordinates [free, free],
    and the number of segments (clusters) it used.

    Each multiple-shooting segment's samples are left out in turn (its continuity gaps kept, so
    its start state is still tied to its neighbours), and the optimum moves, to first order, by
    d_s = (H - H_s)^+ g_s with H_s = J_s^T J_s and g_s = J_s^T r_s the segment's share of the
    Gauss-Newton matrix and of the gradient (the leverage-corrected, "CR3" jackknife). The
    covariance is (G - 1) / G sum_s (d_s - mean d)(d_s - mean d)^T over all G segments of all
    trials. Unlike the HAC, it does not assume that the influence series is stationary with
    correlations shorter than a bandwidth: where the model is wrong, segments that pull the
    parameters different ways (stick phases against fast ones) widen it by their disagreement.
    """
    n = hessian.shape[0]
    shifts = []
    for trial in blocks:
        dense, r = _shooting.dense_rows(trial, n)
        samples = dense.shape[1] - 2  # the rows after them are the two continuity gaps
        for jac, res in zip(dense[:, :samples], r[:, :samples], strict=True):
            left = hessian - jac.T @ jac
            shifts.append(np.linalg.lstsq(left, jac.T @ res, rcond=1e-12)[0][:free])
    d = np.asarray(shifts)
    g = d.shape[0]
    if g < 2:
        return np.full((free, free), np.nan), g
    centred = d - d.mean(axis=0)
    cov = (g - 1) / g * centred.T @ centred
    return 0.5 * (cov + cov.T), g


def widened(hac: np.ndarray, jackknife: np.ndarray) -> np.ndarray:
    """The HAC covariance with each variance raised to the jackknife's where that is larger,
    its correlations kept: S HAC S, S = diag(max(1, sqrt(jackknife_ii / hac_ii))) (positive
    semi-definite as the HAC is). Measured (tests/test_interval_coverage.py, 20 seeds): where the
    model is exact the HAC's 95 % intervals cover 95 % and the jackknife's are 1.2-3x wider
    (100 %); on an independent Karnopp integrator's data the HAC covers 20 %, the jackknife
    more (benchmarks/RESULTS.md)."""
    a, b = np.diag(hac), np.diag(jackknife)
    ok = np.isfinite(b) & (a > 0)
    factor = np.ones_like(a)
    factor[ok] = np.sqrt(np.maximum(b[ok] / a[ok], 1.0))
    return hac * np.outer(factor, factor)


Z95 = 1.959963984540054


def with_step_bias(std: float, bias: float) -> float:
    """A standard deviation whose 95 % interval also holds the simulation step's bias:
    Z95 s' = sqrt((Z95 s)^2 + bias^2), the scatter's half-width and the bias (Richardson's
    estimate, `_summary.substep_check`) in quadrature.

    No resampling of one data set sees a bias that every sample shares, as a step's error is:
    on data from an integrator that is not the fit's (tests/_karnopp_reference.py, 20 seeds)
    the HAC and jackknife intervals held the Coulomb level in under half the seeds, and with
    this term in nearly all, while on data from the fit's own integrator, where the step
    makes no error, they widen 1.6-2.3x (benchmarks/RESULTS.md)."""
    return math.hypot(std, bias / Z95)
