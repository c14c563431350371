"""How a posterior is sampled: the settings of `sample_posterior` that are not its fit, its
priors or where its chain is kept."""

from __future__ import annotations

import dataclasses
import numbers
from typing import Literal

from diffsim import InputError

NUISANCE_MODES = ("auto", "sample", "profile", "hold")
MOVES = ("de", "stretch")


@dataclasses.dataclass(frozen=True)
class SamplerOptions:
    """Settings of the ensemble sampler (`identify.bayes._mcmc.run_chain`) and of what is
    made of its chain.

    Attributes:
        walkers: ensemble size; None: 2 max(16, dimensions + 1). Even, and at least twice
            the sampled dimensions (checked once those are known).
        steps: chain length, counting a resumed part; or "auto": until the chain spans 50
            autocorrelation times and tau has settled (at most `max_steps`).
        seed: the walkers' start, emcee's moves and the posterior-predictive draws
            (0 to 2^32 - 1: emcee's random state takes no more).
        thin: keep every `thin`-th step after the burn-in; None: max(1, floor(min tau / 2)),
            from the chain's own autocorrelation times. The effective sample sizes are the
            chain's either way.
        nuisance: "sample" the multiple-shooting start states and sensor offsets, "profile"
            them, "hold" them at least squares, or "auto" (`identify.bayes._start.prepare`).
        predictive_draws: posterior draws simulated for the predictive bands.
        moves: "de" (differential evolution with a snooker move) or "stretch" (emcee's
            default), `identify.bayes._mcmc`.
        max_steps: where `steps="auto"` stops if the chain has not converged.
    """

    walkers: int | None = None
    steps: int | Literal["auto"] = 2000
    seed: int = 0
    thin: int | None = None
    nuisance: str = "auto"
    predictive_draws: int = 200
    moves: str = "de"
    max_steps: int = 100_000

    def __post_init__(self):
        w = self.walkers
        if w is not None and (not _whole(w) or w < 2 or w % 2):
            raise InputError(
                f"walkers {w!r} must be an even number of at least 2", parameter="walkers"
            )
        if self.steps != "auto":
            if not _whole(self.steps):
                raise InputError(
                    f"steps {self.steps!r} must be a whole number or 'auto'", parameter="steps"
                )
            if self.steps < 1:
                raise InputError(f"steps {self.steps} must be at least 1", parameter="steps")
        if not _whole(self.seed) or not 0 <= self.seed < 2**32:
            raise InputError(
                f"seed {self.seed!r} must be a whole number from 0 to 2^32 - 1", parameter="seed"
            )
        for name in ("thin", "predictive_draws", "max_steps"):
            value = getattr(self, name)
            if (value is not None or name != "thin") and (not _whole(value) or value < 1):
                raise InputError(f"{name} {value!r}: give a whole number >= 1", parameter=name)
        for name, allowed in (("nuisance", NUISANCE_MODES), ("moves", MOVES)):
            if getattr(self, name) not in allowed:
                raise InputError(
                    f"{name} {getattr(self, name)!r} is not one of {allowed}", parameter=name
                )


def _whole(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)
