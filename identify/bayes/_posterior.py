"""sample_posterior(fit) -> Posterior: MCMC from the least-squares optimum, and its outputs.

The chain starts at the output-error optimum of `identify` (walkers drawn from the
Gauss-Newton approximation about it), samples the log-posterior of `identify.bayes._log_posterior`
with emcee (`identify.bayes._mcmc`), and is summarised in physical units:

- MODEL.json: `parameters[name]["posterior"] = {mean, std, q05, q50, q95}` beside the
  least-squares values, and a top-level "mcmc" key with the diagnostics, the priors, the
  noise scales and the posterior-predictive bands;
- MODEL.posterior.npz beside it: `samples` [n, p] in SI units and their `names` [p] (free
  parameters, then `noise_std.TRIAL`), the nuisance samples, and a thinned per-walker `trace`
  [steps, walkers, p] for trace plots.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax.numpy as jnp
import numpy as np

from diffsim import InputError
from diffsim._units import parameter_unit, role_unit
from diffsim.documents.posterior import samples_path, write_samples

from . import _mcmc, _posterior_checks, _posterior_predictive, _priors
from ._log_posterior import (
    FitProblem,
    LogPosterior,
    OutputErrorResiduals,
    curvature_adjustment,
    laplace,
    log_posterior,
    nuisance_profile,
    physical_batch,
    sampled_names,
)

if TYPE_CHECKING:
    from .._identify import ModelFit

_TRACE_STEPS = 1000
MAX_SAMPLED_NUISANCE = 16
_NUISANCE = "nuisance:"


@dataclasses.dataclass(frozen=True)
class Posterior:
    """Posterior samples in physical units and what the chain says of itself."""

    names: tuple[str, ...]  # free parameters, then noise_std.TRIAL
    coordinates: tuple[str, ...]  # a name per sampled coordinate of theta
    units: dict[str, str]
    samples: np.ndarray  # [n, p] SI units
    thetas: np.ndarray  # [n, theta] sampled coordinates (unconstrained, nuisance, log scales)
    log_prob: np.ndarray  # [n]
    trace: np.ndarray  # [steps, walkers, p] thinned whole chain (burn-in included), SI units
    trace_steps: np.ndarray  # [steps] step index of each trace row
    chain: _mcmc.Chain
    priors: dict[str, _priors.PriorSpec]
    likelihood: _priors.Likelihood
    predictive: dict[str, dict]
    held_nuisance: int = 0  # nuisance terms not sampled (profiled or held at least squares)
    nuisance: str = "sampled"  # "sampled", "profiled" or "held"
    adjusted: bool = False  # the likelihood's curvature adjusted to the robust covariance

    def summary(self) -> dict[str, dict[str, float]]:
        """name -> {mean, std, q05, q50, q95}."""
        q = np.quantile(self.samples, (0.05, 0.5, 0.95), axis=0)
        mean, std = self.samples.mean(0), self.samples.std(0, ddof=1)
        return {
            n: {
                "mean": float(mean[i]),
                "std": float(std[i]),
                "q05": float(q[0, i]),
                "q50": float(q[1, i]),
                "q95": float(q[2, i]),
            }
            for i, n in enumerate(self.names)
        }


def checkpoint_path(model_path: str | os.PathLike) -> Path:
    """MODEL.json -> MODEL.mcmc-checkpoint.npz (beside it)."""
    path = Path(model_path)
    return path.with_name(path.stem + ".mcmc-checkpoint.npz")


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


def sample_posterior(fit: ModelFit, **options) -> Posterior:
    """Sample the posterior of one fitted model (`IdentifyResult.chosen`) with emcee; the
    options are those of `sample_problem`."""
    if fit.problem is None:
        raise ValueError("this ModelFit keeps no optimum to start a chain from")
    names = tuple(t["name"] for t in fit.trials)
    covariances = None
    if fit.covariance_robust is not None:
        covariances = (np.asarray(fit.covariance), np.asarray(fit.covariance_robust))
    options.setdefault("covariances", covariances)
    return sample_problem(fit.problem, trial_names=names, std=fit.std, **options)


def sample_problem(
    problem: FitProblem,
    *,
    trial_names: tuple[str, ...],
    std: dict[str, float] | None = None,
    priors: str | os.PathLike | None = None,
    walkers: int | None = None,
    steps: int | str = 2000,
    seed: int = 0,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    progress: Callable[[_mcmc.ChainProgress], None] | None = None,
    predictive_draws: int = 200,
    covariances: tuple[np.ndarray, np.ndarray] | None = None,
    nuisance: str = "auto",
    say: Callable[[str], None] = print,
) -> Posterior:
    """Sample the posterior of an output-error problem with emcee.

    Args:
        problem: the optimum and layout the least-squares fit kept (`ModelFit.problem`).
        trial_names: the name of each trial (channel) of the problem, in order.
        std: least-squares standard deviations (they size the default priors).
        priors: a PRIORS.toml (`identify.bayes._priors`) overriding the defaults.
        walkers: ensemble size (default max(32, 2 x dimensions + 2), even).
        steps: chain length, counting a resumed part, or "auto" (until 50 tau).
        seed: for the walkers' start and emcee's moves.
        checkpoint: `.npz` saved every 100 steps, on Ctrl-C and at the end.
        resume: continue the chain in `checkpoint`.
        progress: called after every step (`identify.bayes._mcmc.ChainProgress`), for a display.
        predictive_draws: posterior draws simulated for the predictive bands.
        covariances: the least-squares fit's (Gauss-Newton, robust) covariances of the free
            physical parameters [free, free]: the likelihood's curvature is adjusted to the
            robust one (unless the priors file says `residuals = "white"`).
        nuisance: "auto", "sample", "profile" or "hold" (`prepare`).
    """
    start = prepare(
        problem,
        trial_names=trial_names,
        std=std,
        priors=priors,
        walkers=walkers,
        seed=seed,
        nuisance=nuisance,
        covariances=covariances,
    )
    chain = _mcmc.run_chain(
        start.log_prob,
        start.initial,
        names=start.coordinates,
        steps=steps,
        seed=seed,
        checkpoint=checkpoint,
        resume=resume,
        progress=progress,
        say=say,
        problem=_problem_digest(problem, start, seed),
    )
    chain = _posterior_checks.checked(start, chain, std or {})
    return _posterior_of(start, chain, problem, trial_names, predictive_draws)


def _problem_digest(problem: FitProblem, start: Start, seed: int) -> str:
    """What a checkpoint's chain depends on: the trials' data and inputs, the optimum it
    starts from (model, friction, fixed and bounded terms), the priors, the likelihood, the
    seed; a checkpoint of another digest is refused on --resume."""
    from diffsim._fingerprint import fingerprint

    options = [repr(sorted((n, s.as_dict()) for n, s in start.priors.items()))]
    options += [repr(start.likelihood.as_dict()), repr(start.coordinates), str(seed)]
    return fingerprint(problem.problems, problem.x, start.initial, options, structure=False)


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
    walkers: int | None = None,
    seed: int = 0,
    nuisance: str = "auto",
    covariances: tuple[np.ndarray, np.ndarray] | None = None,
) -> Start:
    """The log-posterior of an output-error problem and the walkers' start about its optimum.

    `nuisance`: "sample" the segment start states and offsets with the parameters; "profile":
    let them follow the parameters along the linearised least-squares re-solve (the marginal
    posterior to first order); "hold" them at the least-squares optimum (the conditional
    posterior); or "auto": sample them when there are at most `MAX_SAMPLED_NUISANCE` (an
    ensemble sampler's autocorrelation time grows with the dimension; short multiple-shooting
    segments bring two terms each), else profile them.

    `covariances`: (Gauss-Newton, robust) covariances of the free physical parameters; when
    given and the likelihood's residuals are "autocorrelated" (the default), the likelihood's
    curvature is adjusted so that the posterior covariance is the robust one to first order."""
    param, layout = problem.param, problem.layout
    residuals = OutputErrorResiduals(tuple(problem.problems), layout)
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
    if nuisance not in ("auto", "sample", "profile", "hold"):
        raise ValueError(f"nuisance {nuisance!r} is not 'auto', 'sample', 'profile' or 'hold'")
    if nuisance == "auto":
        nuisance = "sample" if m <= MAX_SAMPLED_NUISANCE else "profile"
    sample = nuisance == "sample"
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
    dims = theta.size
    walkers = walkers or 2 * max(16, dims + 1)
    if walkers < 2 * dims or walkers % 2:
        raise InputError(
            f"walkers {walkers} must be even and at least 2 x {dims} dimensions",
            parameter="walkers",
        )
    log_prob = _mcmc.sharded_log_prob(posterior, walkers // 2)  # walkers over the devices
    rng = np.random.default_rng(seed)
    initial = _initial_ensemble(posterior, theta, walkers, rng, log_prob)
    coordinates = _coordinate_names(names, problem.problems if sample else (), trial_names)
    return Start(
        posterior, theta, initial, log_prob, names, tuple(coordinates), specs, likelihood, rng
    )


def _posterior_of(start: Start, chain: _mcmc.Chain, problem, trial_names, predictive_draws):
    posterior, rng, names, dims = start.posterior, start.rng, start.names, start.theta.size
    thetas = chain.samples()
    samples = np.asarray(physical_batch(posterior, jnp.asarray(thetas)))
    trace_rows = np.unique(
        np.linspace(0, chain.steps - 1, min(_TRACE_STEPS, chain.steps)).astype(int)
    )
    trace = np.asarray(
        physical_batch(posterior, jnp.asarray(chain.chain[trace_rows].reshape(-1, dims)))
    )
    draws = thetas[rng.choice(len(thetas), size=min(predictive_draws, len(thetas)), replace=False)]
    lengths = [int(np.count_nonzero(np.asarray(p.weight))) for p in problem.problems]
    periods = [p.inputs.sample_period for p in problem.problems]
    predictive = _posterior_predictive.predictive_bands(
        posterior, draws, names=trial_names, lengths=lengths, sample_periods=periods, rng=rng
    )
    kept_log_prob = chain.log_prob[chain.burn :: chain.thin].reshape(-1)
    joint = problem.layout.joint
    return Posterior(
        names=names,
        coordinates=start.coordinates,
        units={n: _unit(n, joint) for n in names},
        samples=samples,
        thetas=thetas,
        log_prob=kept_log_prob,
        trace=trace.reshape(len(trace_rows), chain.walkers, len(names)),
        trace_steps=trace_rows,
        chain=chain,
        priors=start.priors,
        likelihood=start.likelihood,
        predictive=predictive,
        held_nuisance=0 if start.posterior.held is None else int(start.posterior.held.size),
        nuisance=_nuisance_mode(start.posterior),
        adjusted=start.posterior.adjust is not None,
    )


def _nuisance_mode(posterior: LogPosterior) -> str:
    if posterior.held is None:
        return "sampled"
    return "held" if posterior.profile is None else "profiled"


def _unit(name: str, joint: str) -> str:
    if name.startswith(_priors.NOISE_PREFIX):
        return role_unit("position", joint)
    return parameter_unit(name, joint)


def _coordinate_names(names, problems, trial_names) -> list[str]:
    """A name per sampled coordinate: parameters (as transformed), nuisance, log noise scales."""
    k = len(names) - len(trial_names)
    nuisance = []
    for problem, trial in zip(problems, trial_names[: len(problems)], strict=True):
        for what in ("initial_position", "initial_velocity"):
            nuisance += [f"{_NUISANCE}{trial}.{what}[{s}]" for s in range(problem.segments)]
        if problem.position_offset:
            nuisance.append(f"{_NUISANCE}{trial}.position_offset")
    return list(names[:k]) + nuisance + [f"log {n}" for n in names[k:]]


def posterior_document(
    document: dict[str, Any], posterior: Posterior, *, samples_file: str | os.PathLike
) -> dict[str, Any]:
    """MODEL.json with the posterior beside the least-squares values, and the "mcmc" key."""
    document = dict(document)
    parameters = {n: dict(e) for n, e in document["parameters"].items()}
    summary = posterior.summary()
    for name, stats in summary.items():
        if name in parameters:
            parameters[name]["posterior"] = stats
    document["parameters"] = parameters
    diagnostics = posterior.chain.diagnostics(posterior.coordinates)
    held = posterior.held_nuisance
    diagnostics["nuisance"] = {
        "sampled": "sampled",
        "profiled": "profiled (linearised least-squares re-solve for each parameter set)",
        "held": "held at least squares",
    }[posterior.nuisance]
    diagnostics["likelihood_adjusted"] = posterior.adjusted
    if posterior.nuisance == "held":
        diagnostics["warnings"].append(
            f"the {held} nuisance terms (multiple-shooting segment start states, sensor "
            "offsets) are held at their least-squares values: the intervals are conditional "
            "on them, so somewhat narrow"
        )
    # Report tau and ESS of the physical parameters and noise scales, not of the nuisance.
    physical = [i for i, c in enumerate(posterior.coordinates) if not c.startswith(_NUISANCE)]
    for key, values in (
        ("autocorrelation_time", posterior.chain.tau),
        ("effective_sample_size", posterior.chain.ess),
    ):
        diagnostics[key] = {
            n: float(values[i]) for n, i in zip(posterior.names, physical, strict=True)
        }
    noise = [n for n in posterior.names if n.startswith(_priors.NOISE_PREFIX)]
    diagnostics.update(
        {
            "likelihood": posterior.likelihood.as_dict(),
            "priors": {n: posterior.priors[n].as_dict() for n in posterior.names},
            "noise_std": {n.removeprefix(_priors.NOISE_PREFIX): summary[n] for n in noise},
            "min_effective_sample_size": float(np.min(posterior.chain.ess[physical])),
            "samples_file": Path(samples_file).name,
            "predictive": posterior.predictive,
        }
    )
    document["mcmc"] = diagnostics
    return document


# -- the `diffsim identify --mcmc` step ----------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class McmcRequest:
    """What `--mcmc` asks for, checked before any fitting starts."""

    output: Path  # MODEL.json
    walkers: int | None
    steps: int | str
    seed: int
    priors: Path | None
    resume: bool
    force: bool

    @property
    def samples(self) -> Path:
        return samples_path(self.output)

    @property
    def checkpoint(self) -> Path:
        return checkpoint_path(self.output)


def mcmc_request(
    output, *, walkers=None, steps="2000", seed=0, priors=None, resume=False, force=False
) -> McmcRequest:
    """Validate the `--mcmc` options (`InputError` naming the bad one); nothing is written."""
    from diffsim._files import check_writable

    text = str(steps).strip().lower()
    if text == "auto":
        steps = "auto"
    else:
        try:
            steps = int(text)
        except ValueError:
            raise InputError(
                f"steps {steps!r} is not a whole number or 'auto'", parameter="steps"
            ) from None
        if steps < 1:
            raise InputError(f"steps {steps} must be at least 1", parameter="steps")
    if walkers is not None and (walkers < 2 or walkers % 2):
        raise InputError(
            f"walkers {walkers} must be an even number of at least 2", parameter="walkers"
        )
    request = McmcRequest(
        Path(output),
        walkers,
        steps,
        int(seed),
        None if priors is None else Path(priors),
        bool(resume),
        bool(force),
    )
    if request.priors is not None:
        _priors.read_priors(request.priors)  # a bad file fails now, not after the fit
    if request.resume and not request.checkpoint.exists():
        raise InputError(
            "resume: no checkpoint to continue", path=request.checkpoint, parameter="resume"
        )
    if not request.resume and not force and request.checkpoint.exists():
        raise InputError(
            "exists: a chain of an earlier run; pass resume to continue it or force to start "
            "anew (replacing it)",
            path=request.checkpoint,
            parameter=("resume", "force"),
        )
    # The samples are renamed into place before MODEL.json (`diffsim._files.output_set`):
    # without MODEL.json they are the half of a set a killed run left, which resume redoes.
    check_writable(request.samples, force=force or (request.resume and not request.output.exists()))
    return request


def sample_for_model(
    result,
    document: dict[str, Any],
    request: McmcRequest,
    *,
    progress: Callable[[_mcmc.ChainProgress], None] | None = None,
    say: Callable[[str], None] = print,
) -> tuple[dict[str, Any], Posterior]:
    """Sample the chosen model's posterior, write the samples `.npz` beside MODEL.json, and
    return MODEL.json's document with the posterior in it."""
    posterior = sample_posterior(
        result.chosen,
        priors=request.priors,
        walkers=request.walkers,
        steps=request.steps,
        seed=request.seed,
        checkpoint=request.checkpoint,
        resume=request.resume,
        progress=progress,
        say=say,
    )
    write_samples(
        request.samples,
        posterior,
        force=request.force or (request.resume and not request.output.exists()),
    )
    return posterior_document(document, posterior, samples_file=request.samples), posterior
