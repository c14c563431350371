"""Model selection by information criteria, and warnings about what the data cannot tell.

For Gaussian residuals of unknown variance, with n residuals, k free parameters (physical and
nuisance) and residual sum of squares RSS:

    AIC = n log(RSS / n) + 2 k,        BIC = n log(RSS / n) + k log n.

The model of least BIC is chosen: it penalises extra friction terms more than AIC does, which
suits long, densely sampled trials where a small RSS gain is cheap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

CORRELATION_LIMIT = 0.95
CONDITION_LIMIT = 1e8


def information_criteria(rss: float, n: int, k: int) -> dict[str, float]:
    """AIC and BIC of a least-squares fit."""
    fit = n * math.log(max(rss, 1e-300) / n)
    return {"aic": fit + 2 * k, "bic": fit + k * math.log(n), "parameters": k, "residuals": n}


def choose(criteria: Mapping[str, Mapping[str, float]], by: str = "bic") -> str:
    """The model whose criterion is least."""
    return min(criteria, key=lambda m: criteria[m][by])


def identifiability_warnings(
    names: Sequence[str], correlation: np.ndarray, fisher: np.ndarray
) -> list[str]:
    """Warn, naming the pair, when two parameters' estimates correlate above 0.95, and when the
    Fisher information (J^T J in scale-free coordinates) is ill-conditioned."""
    warnings = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            rho = float(correlation[i, j])
            if abs(rho) > CORRELATION_LIMIT:
                warnings.append(
                    f"{names[i]} and {names[j]} cannot be told apart from these data "
                    f"(correlation {rho:+.3f})"
                )
    if fisher.size:
        scale = np.sqrt(np.abs(np.diag(fisher)))
        scale[scale == 0] = 1.0
        condition = float(np.linalg.cond(fisher / np.outer(scale, scale)))
        if not condition < CONDITION_LIMIT:
            warnings.append(
                f"the Fisher information is ill-conditioned (condition number {condition:.3g}): "
                "some combination of parameters is not identifiable from these data"
            )
    return warnings
