"""benchmarks/mcmc_speed.py's numpy-loop log-posteriors are the JAX one (to 1e-9, as its
docstring says: emcee then draws the same chain from either, so only the time differs).

They drifted once: the JAX posterior came to divide the continuity gaps by each channel's
residual RMS s_c (`LogPosterior.scaled_gaps`) and the numpy loops did not (3e-3 apart on this
case, 7e-6 on the benchmark's, where s_c is nearer 1)."""

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

import identify
from identify.bayes._start import prepare

_BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def mcmc_speed():
    if str(_BENCH) not in sys.path:  # the benchmarks import each other by bare name
        sys.path.insert(0, str(_BENCH))
    return importlib.import_module("mcmc_speed")


@pytest.fixture(scope="module")
def start(mcmc_speed):
    rec = mcmc_speed.recording(1.0, 0.5, 1e-4)  # the benchmark's chirp and swing, shorter
    fit = identify.identify(rec.trials, friction="coulomb").chosen
    return prepare(fit.problem, trial_names=tuple(t["name"] for t in fit.trials), std=fit.std)


@pytest.mark.slow  # a fit and its posterior compiled: 2.5 min on one loaded core
@pytest.mark.parametrize("vectorised", [False, True])
def test_numpy_log_posterior_is_the_jax_one(mcmc_speed, start, vectorised):
    assert not np.allclose(np.asarray(start.posterior.gap_scale), 1.0)  # the term is tested
    thetas = start.initial[:3]
    reference = mcmc_speed.NumpyLogPosterior(start.posterior, vectorised=vectorised)
    expected = np.asarray(start.log_prob(thetas))
    got = np.array([reference(theta) for theta in thetas])
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=0)
