"""sample_posterior(fit) -> Posterior: MCMC from the least-squares optimum, and its outputs.

The chain starts at the output-error optimum of `identify` (walkers drawn from the
Gauss-Newton approximation about it, `identify.bayes._start`), samples the log-posterior of
`identify.bayes._log_posterior` with emcee (`identify.bayes._mcmc`), and is summarised in
physical units; `identify.bayes._document` writes it into MODEL.json and
`diffsim.documents.posterior` its samples beside it.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from diffsim._units import parameter_unit, role_unit

from . import _mcmc, _posterior_checks, _posterior_predictive, _priors
from ._log_posterior import FitProblem, LogPosterior, physical_batch
from ._options import SamplerOptions
from ._start import Start, prepare

if TYPE_CHECKING:
    from .._identify import ModelFit

_TRACE_STEPS = 1000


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


def sample_posterior(
    fit: ModelFit,
    *,
    options: SamplerOptions | None = None,
    priors: str | os.PathLike | None = None,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    progress: Callable[[_mcmc.ChainProgress], None] | None = None,
    say: Callable[[str], None] | None = None,
) -> Posterior:
    """Sample the posterior of one fitted model (`IdentifyResult.chosen`) with emcee.

    The default priors are sized by the fit's standard deviations, and the likelihood's
    curvature is adjusted to its robust covariance (`sample_problem`); the other arguments are
    `sample_problem`'s."""
    if fit.problem is None:
        raise ValueError("this ModelFit keeps no optimum to start a chain from")
    covariances = None
    if fit.covariance_robust is not None:
        covariances = (np.asarray(fit.covariance), np.asarray(fit.covariance_robust))
    return sample_problem(
        fit.problem,
        trial_names=tuple(t["name"] for t in fit.trials),
        std=fit.std,
        options=options,
        priors=priors,
        covariances=covariances,
        checkpoint=checkpoint,
        resume=resume,
        progress=progress,
        say=say,
    )


def sample_problem(
    problem: FitProblem,
    *,
    trial_names: tuple[str, ...],
    std: dict[str, float] | None = None,
    options: SamplerOptions | None = None,
    priors: str | os.PathLike | None = None,
    covariances: tuple[np.ndarray, np.ndarray] | None = None,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    progress: Callable[[_mcmc.ChainProgress], None] | None = None,
    say: Callable[[str], None] | None = None,
) -> Posterior:
    """Sample the posterior of an output-error problem with emcee.

    Args:
        problem: the optimum and layout the least-squares fit kept (`ModelFit.problem`).
        trial_names: the name of each trial (channel) of the problem, in order.
        std: least-squares standard deviations (they size the default priors).
        options: walkers, steps, seed, thinning, nuisance, ... (`SamplerOptions`).
        priors: a PRIORS.toml (`identify.bayes._priors`) overriding the defaults.
        covariances: the least-squares fit's (Gauss-Newton, robust) covariances of the free
            physical parameters [free, free]: the likelihood's curvature is adjusted to the
            robust one (unless the priors file says `residuals = "white"`).
        checkpoint: `.npz` saved every 100 steps, on Ctrl-C and at the end.
        resume: continue the chain in `checkpoint`.
        progress: called after every step (`identify.bayes._mcmc.ChainProgress`), for a display.
        say: where the chain's messages go (a resume, checkpoints and the auto length when
            there is no `progress`); None: nowhere (the library prints nothing).
    """
    options = options or SamplerOptions()
    start = prepare(
        problem,
        trial_names=trial_names,
        std=std,
        priors=priors,
        options=options,
        covariances=covariances,
    )
    chain = _mcmc.run_chain(
        start.log_prob,
        start.initial,
        names=start.coordinates,
        steps=options.steps,
        seed=options.seed,
        checkpoint=checkpoint,
        resume=resume,
        max_steps=options.max_steps,
        progress=progress,
        moves=options.moves,
        say=say,
        problem=_problem_digest(problem, start, options.seed),
    )
    if options.thin is not None:
        chain = dataclasses.replace(chain, thin=options.thin)
    chain = _posterior_checks.checked(start, chain, std or {})
    return _posterior_of(start, chain, problem, trial_names, options.predictive_draws)


def _problem_digest(problem: FitProblem, start: Start, seed: int) -> str:
    """What a checkpoint's chain depends on: the trials' data and inputs, the optimum it
    starts from (model, friction, fixed and bounded terms), the priors, the likelihood, the
    seed; a checkpoint of another digest is refused on --resume."""
    from diffsim._fingerprint import fingerprint

    options = [repr(sorted((n, s.as_dict()) for n, s in start.priors.items()))]
    options += [repr(start.likelihood.as_dict()), repr(start.coordinates), str(seed)]
    return fingerprint(problem.problems, problem.x, start.initial, options, structure=False)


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
