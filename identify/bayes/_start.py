"""Where a chain starts: the log-posterior of an output-error problem, its priors, and the
walkers drawn about the least-squares optimum (`prepare`)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

import diffsim
from diffsim import InputError

from . import _mcmc, _priors
from ._log_posterior import (
    FitProblem,
    LogPosterior,
    OutputErrorResiduals,
    curvature_adjustment,
    laplace,
    log_posterior,
    nuisance_profile,
    sampled_names,
)
from ._options import SamplerOptions

MAX_SAMPLED_NUISANCE = 16
NUISANCE = "nuisance:"  # the prefix of a nuisance coordinate's name


@dataclasses.dataclass(frozen=True)
class Start:
    """Everything a chain starts from: the log-posterior, its optimum and the walkers."""

    posterior: LogPosterior
    theta: np.ndarray  # the least-squares optimum, log noise scales at the residuals' RMS
    initial: np.ndarray  # [walkers, theta]
    log_prob: Callable[[np.ndarray], np.ndarray]  # emcee's vectorized log-probability
    names: tuple[str, ...]
    coordinates: tuple[str, ...]
    priors: dict[str, _priors.PriorSpec]
    likelihood: _priors.Likelihood
    rng: np.random.Generator


def prepare(
    problem: FitProblem,
    *,
    trial_names: tuple[str, ...],
    std: dict[str, float] | None = None,
    priors: str | os.PathLike | None = None,
    options: SamplerOptions | None = None,
    covariances: tuple[np.ndarray, np.ndarray] | None = None,
) -> Start:
    """The log-posterior of an output-error problem and the walkers' start about its optimum.

    `options.nuisance`: "sample" the segment start states and offsets with the parameters;
    "profile": let them follow the parameters along the linearised least-squares re-solve (the
    marginal posterior to first order); "hold" them at the least-squares optimum (the
    conditional posterior); or "auto": sample them when there are at most
    `MAX_SAMPLED_NUISANCE` (an ensemble sampler's autocorrelation time grows with the
    dimension; short multiple-shooting segments bring two terms each), else profile them.
    `options.walkers` and `options.seed` size and seed the ensemble.

    `covariances`: (Gauss-Newton, robust) covariances of the free physical parameters; when
    given and the likelihood's residuals are "autocorrelated" (the default), the likelihood's
    curvature is adjusted so that the posterior covariance is the robust one to first order."""
    options = options or SamplerOptions()
    param, layout = problem.param, problem.layout
    residuals = OutputErrorResiduals(tuple(problem.problems), layout)  # unroll set below
    k = len(param.free)
    x = np.asarray(problem.x, dtype=np.float64)
    data, _ = residuals(param.physical(jnp.asarray(x[:k])), jnp.asarray(x[k:]))
    channel, mask, noise = residuals.channels()
    rss = np.bincount(channel, weights=mask * np.asarray(data) ** 2)
    rms = np.sqrt(rss / np.maximum(np.bincount(channel, weights=mask), 1.0))
    u = np.log(np.maximum(rms, 1e-6))
    names = sampled_names(param, trial_names)
    values = {n: float(param.physical(jnp.asarray(x[:k]))[n]) for n in param.free}
    values.update({names[k + c]: float(noise[c] * rms[c]) for c in range(len(trial_names))})
    specs, likelihood = _priors_of(names, values, std or {}, param, priors)
    m = sum(layout.sizes)
    nuisance = options.nuisance
    if nuisance == "auto":
        nuisance = "sample" if m <= MAX_SAMPLED_NUISANCE else "profile"
    sample = nuisance == "sample"
    dims = k + (m if sample else 0) + u.size
    walkers = options.walkers or 2 * max(16, dims + 1)
    if walkers < 2 * dims:
        raise InputError(
            f"walkers {walkers} must be even and at least 2 x {dims} dimensions",
            parameter="walkers",
        )
    # Each call simulates half the ensemble's segments together: the loop shape for that batch.
    batch = walkers // 2 * max(p.segments for p in problem.problems)
    residuals = dataclasses.replace(residuals, unroll=diffsim.loop_unroll(batch))
    prior_ = _priors.prior([specs[n] for n in names])
    gap_scale = np.exp(u)  # the fit's weight of the continuity gaps relative to the data
    full = log_posterior(param, residuals, prior_, likelihood, m, gap_scale=gap_scale)
    theta_full = np.concatenate([x, u])
    profile = nuisance_profile(full, theta_full) if nuisance == "profile" and m else None
    adjust = None
    if covariances is not None and likelihood.residuals == "autocorrelated" and k:
        d = np.asarray(param.jacobian(x[:k]))
        plain, robust = (np.asarray(c) / np.outer(d, d) for c in covariances)
        if np.all(np.isfinite(plain)) and np.all(np.isfinite(robust)):
            adjust = curvature_adjustment(plain, robust)
    posterior = log_posterior(
        param,
        residuals,
        prior_,
        likelihood,
        m,
        held=None if sample else x[k:],
        profile=profile,
        anchor=x[:k],
        adjust=adjust,
        gap_scale=gap_scale,
    )
    theta = np.concatenate([x if sample else x[:k], u])
    log_prob = _mcmc.sharded_log_prob(posterior, walkers // 2)  # walkers over the devices
    rng = np.random.default_rng(options.seed)
    initial = _initial_ensemble(posterior, theta, walkers, rng, log_prob)
    coordinates = _coordinate_names(names, problem.problems if sample else (), trial_names)
    return Start(
        posterior, theta, initial, log_prob, names, tuple(coordinates), specs, likelihood, rng
    )


def _initial_ensemble(
    posterior: LogPosterior, theta: np.ndarray, walkers: int, rng: np.random.Generator, log_prob
) -> np.ndarray:
    """Walkers from N(theta, Laplace covariance); any that land where the posterior is zero
    (outside a prior, a diverging simulation) are drawn again, closer."""
    cov = laplace(posterior, theta)
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    root = v * np.sqrt(np.clip(w, 0.0, None))
    ensemble = theta + rng.standard_normal((walkers, theta.size)) @ root.T
    for shrink in 0.5 ** np.arange(1, 20):
        bad = ~np.isfinite(log_prob(ensemble))
        if not bad.any():
            return ensemble
        ensemble[bad] = theta + shrink * rng.standard_normal((int(bad.sum()), theta.size)) @ root.T
    raise InputError("the posterior is zero about the least-squares optimum: check the priors")


def _priors_of(posterior_names, values, std, param, priors_file):
    bounds = {
        n: (float(param.low[i]), float(param.high[i]))
        for i, (n, k) in enumerate(zip(param.free, param.kinds, strict=True))
        if k == "logistic"
    }
    specs = _priors.default_priors(posterior_names, values, std, bounds)
    likelihood = _priors.Likelihood()
    if priors_file is not None:
        overrides, chosen = _priors.read_priors(priors_file)
        specs = _priors.merge_priors(specs, overrides, values, path=priors_file)
        likelihood = chosen or likelihood
    return specs, likelihood


def _coordinate_names(names, problems, trial_names) -> list[str]:
    """A name per sampled coordinate: parameters (as transformed), nuisance, log noise scales."""
    k = len(names) - len(trial_names)
    nuisance = []
    for problem, trial in zip(problems, trial_names[: len(problems)], strict=True):
        for what in ("initial_position", "initial_velocity"):
            nuisance += [f"{NUISANCE}{trial}.{what}[{s}]" for s in range(problem.segments)]
        if problem.position_offset:
            nuisance.append(f"{NUISANCE}{trial}.position_offset")
    return list(names[:k]) + nuisance + [f"log {n}" for n in names[k:]]
