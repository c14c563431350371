"""What a finished chain must say of itself before its numbers are reported (issue 14).

The posterior samples the same cost the least-squares fit minimised
(`identify.bayes._log_posterior`), so two invariants hold for a sampler that did its job, and both are checked on every run (a few
array operations on the kept samples):

1. The best log-posterior among the kept samples (burn-in discarded) is not below the one at the
   least-squares optimum by more than the priors' difference between the two points and the
   shortfall of the best of the draws from the mode: half the 99 % quantile of chi^2 with the
   sampled dimensions (a posterior draw lies 1/2 chi^2_d below the mode). A chain whose best
   sample fits worse than that has drifted away from the data: `PosteriorError`, never a
   quiet result.
2. Each channel's noise scale, whose posterior follows the residuals' RMS, has its median
   within `NOISE_EXCESS` of the least-squares residual RMS (the likelihood is evaluated within
   the Gauss-Newton spread of the optimum, where the RMS grows by a fraction k / n): a chain
   whose residuals are larger fits worse, whatever its log-posterior says (issue 14's chain
   sat at a noise std 100 times the RMS, its log-posterior higher than the optimum's through a
   misweighted continuity term): `PosteriorError`.
3. Each free parameter's posterior median lies within `MEDIAN_STDS` least-squares std of the
   optimum. When it does not, the samples are split into those near the optimum (every free
   parameter within `MEDIAN_STDS` std) and those away from it:
   - both hold at least `MODE_SHARE` of the samples: the posterior is multimodal, and a warning
     names the parameters and both modes' medians;
   - nearly all are away and fit worse than the optimum (log-posterior below invariant 1's
     bound): `PosteriorError`, the chain drifted to a worse fit;
   - nearly all are away and fit better: the least-squares optimum is a local one (or the priors
     pull the posterior away): a warning with both modes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import jax.numpy as jnp
import numpy as np
import scipy.stats

from diffsim import InputError

from ._log_posterior import physical_batch
from ._priors import NOISE_PREFIX

MEDIAN_STDS = 3.0
NOISE_EXCESS = 0.1
MODE_SHARE = 0.05
_BEST_QUANTILE = 0.99


class PosteriorError(InputError):
    """The chain disagrees with the data it was sampled from (it is reported like bad input:
    one line, exit 2; nothing of the chain is written)."""


def best_shortfall(dimensions: int) -> float:
    """How far below the mode the best of a chain's draws may lie [nats]."""
    return 0.5 * float(scipy.stats.chi2(max(dimensions, 1)).ppf(_BEST_QUANTILE))


def check_chain(
    *,
    names: Sequence[str],
    values: Mapping[str, float],
    std: Mapping[str, float],
    samples: np.ndarray,
    log_prob: np.ndarray,
    optimum_log_prob: float,
    optimum_log_prior: float,
    best_log_prior: float,
    dimensions: int,
) -> list[str]:
    """Warnings about a finished chain; raises `PosteriorError` when it drifted to a worse fit.

    Args:
        names: of the columns of `samples` (free parameters, then noise scales).
        values, std: the least-squares optimum and its std of the free parameters; `values`
            also holds each channel's residual RMS there under its noise name.
        samples: kept posterior samples [n, p] (physical units); log_prob [n] theirs.
        optimum_log_prob: the log-posterior at the least-squares optimum.
        optimum_log_prior, best_log_prior: the log-prior (with its Jacobians) there and at the
            best kept sample.
        dimensions: sampled coordinates.
    """
    best = float(np.max(log_prob))
    floor = (
        optimum_log_prob - max(optimum_log_prior - best_log_prior, 0.0) - best_shortfall(dimensions)
    )
    if not best >= floor:
        raise PosteriorError(
            f"MCMC: the chain drifted to a worse fit: its best log-posterior {best:.6g} is "
            f"{optimum_log_prob - best:.3g} below the least-squares optimum's "
            f"({optimum_log_prob:.6g}; the priors allow {optimum_log_prob - floor:.3g}); "
            "its samples are not reported"
        )
    for i, name in enumerate(names):
        if name.startswith(NOISE_PREFIX) and name in values:
            median = float(np.median(samples[:, i]))
            if not median <= (1 + NOISE_EXCESS) * values[name]:
                raise PosteriorError(
                    f"MCMC: the chain drifted to a worse fit: the median {name} is {median:.3g}, "
                    f"{median / values[name]:.3g} times the least-squares residual RMS "
                    f"{values[name]:.3g}; its samples are not reported"
                )
    free = [i for i, n in enumerate(names) if n in values and std.get(n, 0.0) > 0]
    if not free:
        return []
    z = np.stack(
        [(samples[:, i] - values[names[i]]) / std[names[i]] for i in free], axis=1
    )  # [n, free] in least-squares std
    off = [i for i, column in zip(free, z.T, strict=True) if abs(np.median(column)) > MEDIAN_STDS]
    if not off:
        return []
    near = np.all(np.abs(z) <= MEDIAN_STDS, axis=1)
    share = float(np.mean(near))
    far_best = float(np.max(log_prob[~near]))

    def modes(mask) -> str:
        return ", ".join(f"{names[i]} {np.median(samples[mask, i]):.6g}" for i in off)

    optimum = ", ".join(f"{names[i]} {values[names[i]]:.6g}" for i in off)
    if MODE_SHARE <= share <= 1 - MODE_SHARE:
        return [
            f"MCMC: the posterior is multimodal: {share:.0%} of the samples lie about the "
            f"least-squares optimum ({modes(near)}), {1 - share:.0%} about another mode "
            f"({modes(~near)}); its medians and intervals span both"
        ]
    if far_best < floor:
        raise PosteriorError(
            f"MCMC: the chain drifted to a worse fit: its medians ({modes(~near)}) lie over "
            f"{MEDIAN_STDS:g} least-squares std from the optimum ({optimum}), where the "
            f"log-posterior is {optimum_log_prob - far_best:.3g} lower; its samples are not "
            "reported"
        )
    return [
        f"MCMC: the posterior's mode ({modes(~near)}) lies over {MEDIAN_STDS:g} least-squares "
        f"std from the least-squares optimum ({optimum}) and fits better (log-posterior "
        f"{far_best - optimum_log_prob:+.3g}): the least-squares optimum is a local one, or "
        "the priors pull the posterior away from it"
    ]


def checked(start, chain, std: Mapping[str, float]):
    """`chain` (an `_mcmc.Chain` from `_posterior.Start` `start`) with `check_chain`'s warnings
    added; raises `PosteriorError` when it drifted to a worse fit."""
    posterior = start.posterior
    thetas = chain.samples()
    kept = chain.log_prob[chain.burn :: chain.thin].reshape(-1)
    best = thetas[int(np.argmax(kept))]
    optimum = np.asarray(posterior.physical(jnp.asarray(start.theta)))
    values = dict(zip(start.names, optimum, strict=True))
    warnings = check_chain(
        names=start.names,
        values={n: float(v) for n, v in values.items()},
        std=std,
        samples=np.asarray(physical_batch(posterior, jnp.asarray(thetas))),
        log_prob=kept,
        optimum_log_prob=float(start.log_prob(start.theta[None])[0]),
        optimum_log_prior=float(posterior.log_prior(jnp.asarray(start.theta))),
        best_log_prior=float(posterior.log_prior(jnp.asarray(best))),
        dimensions=start.theta.size,
    )
    return dataclasses.replace(chain, warnings=list(chain.warnings) + warnings)
