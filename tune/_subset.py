"""optimise_subset: the posterior samples the robust optimiser works on when there are more
than it needs (`tune.Solver.samples`); the fresh verification still runs over all of them.

Which samples matter is known before any simulation: the constraints bind at the lowest total
damping (it sets the passivity limit and shrinks the coupled loop's stability radii) and at
the extremes of inertia, and the objective is a mean, which an even stratification by damping
estimates with less error than a random draw of the same size. So the subset is

- the k + 1 lowest-damping samples, k = floor((1 - fraction) n): every sample the quantile
  over all n could land on for a constraint that worsens as damping falls;
- the 2 lowest- and 2 highest-inertia samples of the rest;
- the rest of the budget one sample per stratum of the remaining samples ranked by damping
  (the middle of each stratum), weighted by the stratum's size, so the weighted mean over
  the subset estimates the mean over all n.

No random numbers: the same posterior gives the same subset, so a checkpoint resumes the
problem that wrote it bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from jaxtyping import Float, Int

INERTIA_EXTREMES = 2  # per side


class Subset(NamedTuple):
    indices: Int[np.ndarray, " m"]  # into the n samples, ascending
    weights: Float[np.ndarray, " m"]  # how many of the n samples each stands for (sum n)
    chosen: str  # how, in words


def optimise_subset(
    damping: Float[np.ndarray, " n"],
    inertia: Float[np.ndarray, " n"],
    budget: int | None,
    fraction: float,
) -> Subset:
    """At most `budget` of the n samples (all when `budget` is None or >= n)."""
    damping, inertia = np.asarray(damping, float), np.asarray(inertia, float)
    n = damping.shape[0]
    if budget is None or budget >= n:
        return Subset(np.arange(n), np.ones(n), f"all {n} samples")
    if budget < 1:
        raise ValueError(f"samples must be at least 1 (or None: all), got {budget}")
    by_damping = np.argsort(damping, kind="stable")
    tail = min(math.floor((1.0 - fraction) * n) + 1, max(1, budget // 2))
    chosen = list(by_damping[:tail])
    rest = [int(i) for i in by_damping[tail:]]
    extremes = _inertia_extremes(rest, inertia, min(2 * INERTIA_EXTREMES, budget - tail))
    chosen += extremes
    rest = [i for i in rest if i not in set(extremes)]  # still ranked by damping
    strata = budget - len(chosen)
    edges = np.floor(np.arange(strata + 1) * len(rest) / max(strata, 1)).astype(int)
    middles = [rest[(lo + hi - 1) // 2] for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    weights = {int(i): 1.0 for i in chosen}
    weights.update(
        {int(i): float(hi - lo) for i, lo, hi in zip(middles, edges[:-1], edges[1:], strict=True)}
    )
    indices = np.array(sorted(weights))
    how = (
        f"{len(weights)} of {n}: the {tail} lowest-damping samples, the {len(extremes)} "
        f"extremes of inertia among the rest, and {len(middles)} evenly spaced by damping over "
        f"the remaining {len(rest)} (each weighted by the samples its stratum holds)"
    )
    return Subset(indices, np.array([weights[int(i)] for i in indices]), how)


def _inertia_extremes(candidates: list[int], inertia, count: int) -> list[int]:
    """Up to `count` samples alternating lowest and highest inertia among `candidates`."""
    ranked = sorted(candidates, key=lambda i: (inertia[i], i))
    out: list[int] = []
    low, high = 0, len(ranked) - 1
    while len(out) < count and low <= high:
        out.append(ranked[low])
        low += 1
        if len(out) < count and low <= high:
            out.append(ranked[high])
            high -= 1
    return out
