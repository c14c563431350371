"""Fit metrics of a simulated against a measured signal, and a residual whiteness test."""

from __future__ import annotations

import math

import numpy as np
import scipy.stats


def rmse(measured: np.ndarray, predicted: np.ndarray) -> float:
    """Root mean square error, in the signal's unit."""
    return float(np.sqrt(np.mean(np.square(measured - predicted))))


def relative_error(measured: np.ndarray, predicted: np.ndarray) -> float:
    """100 ||y - yhat|| / ||y|| [%] (EMPS paper, eq. 11)."""
    norm = float(np.linalg.norm(measured))
    return 100 * float(np.linalg.norm(measured - predicted)) / norm if norm > 0 else math.nan


def fit_percent(measured: np.ndarray, predicted: np.ndarray) -> float:
    """100 (1 - ||y - yhat|| / ||y - mean y||) [%]: 100 is perfect, 0 is the mean's fit."""
    spread = float(np.linalg.norm(measured - np.mean(measured)))
    if spread == 0:
        return math.nan
    return 100 * (1 - float(np.linalg.norm(measured - predicted)) / spread)


def ljung_box(residuals: np.ndarray, lags: int | None = None) -> tuple[float, float]:
    """Ljung-Box statistic Q = n (n + 2) sum_k r_k^2 / (n - k) over `lags` autocorrelations,
    and its p-value under whiteness (chi-squared with `lags` degrees of freedom)."""
    e = np.asarray(residuals, dtype=np.float64) - np.mean(residuals)
    n = e.size
    lags = min(20, max(1, n // 10)) if lags is None else lags
    denominator = float(np.dot(e, e))
    if denominator == 0 or n <= lags + 1:
        return math.nan, math.nan
    r = np.array([np.dot(e[k:], e[:-k]) / denominator for k in range(1, lags + 1)])
    q = n * (n + 2) * float(np.sum(r**2 / (n - np.arange(1, lags + 1))))
    return q, float(scipy.stats.chi2.sf(q, lags))


def fit_metrics(measured: np.ndarray, predicted: np.ndarray, noise: float) -> dict:
    """All of the above, as JSON-able numbers; the whiteness test runs on the residuals."""
    statistic, p_value = ljung_box(measured - predicted)
    return {
        "samples": int(measured.size),
        "rmse": rmse(measured, predicted),
        "relative_error_percent": relative_error(measured, predicted),
        "fit_percent": fit_percent(measured, predicted),
        "noise_std": float(noise),
        "ljung_box": {"statistic": statistic, "p_value": p_value},
    }
