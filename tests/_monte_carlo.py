"""Tolerances of statistical tests from their Monte Carlo error, not picked by hand.

An estimate from a chain with effective sample size `ess` scatters about its exact value by

- a mean: std / sqrt(ess);
- a standard deviation: std sqrt((kappa + 2) / (4 ess)), kappa the excess kurtosis of the
  distribution (0 for a Gaussian, 6 / (nu - 4) for a Student-t with nu dof);
- a median: 1 / (2 f(median) sqrt(ess)), f the density there;
- a coverage fraction over n independent cases: sqrt(p (1 - p) / n).

Each helper returns `K` of those standard errors: a correct sampler fails such a check once in
about 16 000 runs (two-sided normal tail at 4 sigma), a 5 % bias at 32 x 4000 draws does not pass.
"""

from __future__ import annotations

import math

import numpy as np

K = 4.0


def mean_tolerance(std, ess, k: float = K):
    return k * np.asarray(std) / np.sqrt(ess)


def std_tolerance(std, ess, excess_kurtosis=0.0, k: float = K):
    return (
        k * np.asarray(std) * np.sqrt((np.asarray(excess_kurtosis) + 2.0) / (4.0 * np.asarray(ess)))
    )


def median_tolerance(density_at_median, ess, k: float = K):
    return k / (2.0 * np.asarray(density_at_median) * np.sqrt(ess))


def coverage_bounds(p: float, n: int, k: float = 3.0) -> tuple[float, float]:
    """(low, high) of a coverage fraction of nominal p over n independent cases, k sigma."""
    half = k * math.sqrt(p * (1 - p) / n)
    return max(0.0, p - half), min(1.0, p + half)
