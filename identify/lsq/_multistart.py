"""Restarts along a washboard: escape the neighbouring local minima of stick-slip fits.

With Stribeck friction the output-error cost, as a function of `stribeck_velocity`, is a
washboard: the integrator's stick and slip decisions are taken once per substep, so a small
change of the Stribeck curve moves a breakaway or a reversal by a whole substep somewhere in
the trials, and the cost has a ladder of local minima a few per cent apart (on a synthetic
chirp plus free swing: minima at -9 %, 0 % and +10 % of the true value, the outer two worse by
some 400 in chi^2, each a proper Gauss-Newton minimum where the local model predicts no gain).
Levenberg-Marquardt stops in whichever rung the start leads it to, with intervals of that rung,
far narrower than the distance to the right one.

The remedy is a discrete descent over rungs: from the optimum, restart the solver with the
washboard coordinate moved by a few fixed factors (the other parameters and the nuisance kept,
so the solver adapts them from close by), keep the first restart that lowers the cost, and
repeat from there until no restart does. Restarts reuse the compiled solve (same shapes), and
each costs one fit; a fit already at the global rung pays for one round of them.

Since the integrator locates a friction reversal within its substep (c052391) and the solver
bounds its steps (`_output_error.MAX_MOVE`), the rungs are rarer: over the 20 seeds of the
acceptance sweep (tests/test_identify_coverage.py, equation-error start) no restart was
accepted, and each candidate went back to the first optimum in 3-4 iterations (a round: some
15 iterations, about half of a fit's total); from the benchmark's 2x start, one of seeds 0-3
(seed 2) still took one. The round stays as the safety net it is.

Far starts are another matter: from a user's start twice the truth, a free swing's Stribeck fit
lands in a far basin (static +705 %, 96.9 % fit, "converged") that no rung move reaches. A
multi-start covers the neighbourhood instead (`sobol_starts`, `batched`): a scrambled Sobol
set of starts, each free magnitude (inertia, damping, friction, gravity...) log-uniform within
a factor `SPREAD` of the start, bounded ones uniform in their bounds, signed ones (offset,
gravity angle: the data pin them) at the start; every start solved at once by one `vmap`ed
Levenberg-Marquardt loop (one compiled program for the batch), and the lowest cost kept.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import scipy.stats

from .._parameters import Parameterisation

# Parameters whose cost is a washboard (restarted along), where free.
WASHBOARD = ("stribeck_velocity",)
# Factors the washboard coordinate is moved by, nearest rungs first.
FACTORS = (1.1, 1 / 1.1, 1.25, 1 / 1.25)
ROUNDS = 4  # most rounds of restarts (each started from the best optimum so far)
SPREAD = 4.0  # a multistart's magnitudes lie within this factor of the start, either way


def shifted(param: Parameterisation, x: np.ndarray, name: str, factor: float) -> np.ndarray:
    """x with the free physical parameter `name` multiplied by `factor` (kept in its bounds)."""
    k = len(param.free)
    values = param.values(x[:k])
    i = param.free.index(name)
    value = values[name] * factor
    low, high = float(param.low[i]), float(param.high[i])
    if param.kinds[i] == "logistic":
        margin = 1e-6 * (high - low)
        value = min(max(value, low + margin), high - margin)
    values[name] = value
    out = np.array(x, dtype=np.float64, copy=True)
    out[:k] = param.internal(values)
    return out


def descend(
    solve: Callable[[np.ndarray], object],
    fit,
    param: Parameterisation,
    names: Sequence[str],
    *,
    factors: Sequence[float] = FACTORS,
    rounds: int = ROUNDS,
    gain: float = 1e-6,
) -> tuple[object, list[dict]]:
    """Restart `solve` (x0 -> fit with .x and .cost) from `fit` with each of `names` moved by
    each factor; keep a restart whose cost is lower by more than `gain` of the cost.

    Returns the best fit and a log of the restarts (name, factor, cost, accepted).
    """
    best, log = fit, []
    for _ in range(rounds):
        improved = False
        for name in names:
            for factor in factors:
                candidate = solve(shifted(param, best.x, name, factor))
                better = math.isfinite(candidate.cost) and (
                    candidate.cost < best.cost - gain * abs(best.cost)
                )
                log.append(
                    {"parameter": name, "factor": factor, "cost": float(candidate.cost),
                     "accepted": bool(better)}
                )  # fmt: skip
                if better:
                    best, improved = candidate, True
                    break
            if improved:
                break
        if not improved:
            break
    return best, log


def sobol_starts(param: Parameterisation, x0: np.ndarray, count: int, *, seed: int = 0):
    """`count` starts [count, n] around `x0` (a scrambled Sobol set; the nuisance as in x0)."""
    k = len(param.free)
    values = param.values(x0[:k])
    # Sobol points are balanced in powers of two; the first `count` of the next are kept.
    u = scipy.stats.qmc.Sobol(max(k, 1), scramble=True, seed=seed)
    u = u.random_base2(max(0, math.ceil(math.log2(count))))[:count]
    out = np.repeat(np.asarray(x0, dtype=np.float64)[None], count, axis=0)
    for i, (name, kind) in enumerate(zip(param.free, param.kinds, strict=True)):
        if kind == "linear":
            continue
        for row in range(count):
            if kind == "logistic":
                low, high = float(param.low[i]), float(param.high[i])
                moved = low + (high - low) * (0.02 + 0.96 * u[row, i])
            else:
                moved = max(values[name], 1e-12) * SPREAD ** (2 * u[row, i] - 1)
            out[row, i] = param.internal(dict(values, **{name: moved}))[i]
    return out


def batched(fit, starts: np.ndarray, solve_batch: Callable) -> tuple[object, dict]:
    """The better of `fit` and the best of the batched solves from `starts` (`solve_batch(starts)
    -> (best fit, costs, converged)`: `_output_error.fit_output_error_batch`), and a log."""
    best, costs, converged = solve_batch(starts)
    better = math.isfinite(best.cost) and best.cost < fit.cost
    log = {
        "start": f"multistart of {len(starts)} (Sobol, within {SPREAD:g}x)",
        "cost": float(best.cost),
        "costs": [float(c) for c in costs],
        "converged": int(np.sum(converged)),
        "accepted": bool(better),
    }
    return (best if better else fit), log
