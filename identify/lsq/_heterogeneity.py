"""Do the trials of a joint fit agree? A heterogeneity test of each parameter (issue 14).

Several trials fitted jointly give one estimate and intervals that assume one set of parameters
explains them all. Three releases of one real pendulum, each fitted alone, gave damping 0.26,
0.33 and 0.22 with stds that put them up to 2.7 combined std apart: the joint intervals then
describe none of them. Here each trial's own estimate is taken from the joint optimum x* by the
Gauss-Newton step of that trial's residuals alone (its share of the gradient g_t and of the
Gauss-Newton matrix H_t, over the shared parameters and its own nuisance terms):

    x_t = x* - H_t^+ g_t,      var(x_t) = max(Gauss-Newton, HAC) of the trial alone,

the white-noise variance s_t^2 H_t^+ (s_t^2 the trial's mean squared scaled residual) floored
under the robust one (`_covariance.robust` of the trial alone), as the posterior's curvature
adjustment is. A parameter counts for a trial only when that trial determines it (no part of it
along a direction H_t cannot see: a chirp tells nothing of gravity, a free swing alone only
ratios to the inertia). For each parameter determined by m >= 2 trials, Cochran's

    Q = sum_t (x_t - x*)^2 / var(x_t)   ~ chi^2(m - 1) if the trials agree,

and a warning names the parameter, the trials and their estimates when its p-value is below
`ALPHA` / (number of parameters tested): a family-wise false-alarm rate of `ALPHA` per fit
(Bonferroni), and the Birge ratio sqrt(Q / (m - 1)) by which the joint std would have to grow to
hold the spread. The joint intervals themselves are left as they are.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import equinox as eqx
import numpy as np
import scipy.stats

from . import _covariance, _shooting

ALPHA = 0.01
_NULL = 1e-9  # eigenvalues of H_t below this fraction of its largest: directions it cannot see
_SEEN = 1e-6  # a parameter is determined by a trial when this little of it lies in those


@dataclasses.dataclass(frozen=True)
class TrialEstimates:
    """Each trial's own estimate of the free coordinates and its variance, NaN where the
    trial does not determine that coordinate."""

    shift: np.ndarray  # [trials, free] x_t - x*, unconstrained coordinates
    variance: np.ndarray  # [trials, free]


def trial_estimates(hessian: np.ndarray, blocks: Sequence, free: int) -> TrialEstimates:
    """One Gauss-Newton step of each trial's residuals alone from the joint optimum."""
    n = hessian.shape[0]
    shifts, variances = [], []
    for trial in blocks:
        dense, r = _shooting.dense_rows(trial, n)
        jac, res = dense.reshape(-1, n), r.reshape(-1)
        used = np.flatnonzero(np.any(jac != 0, axis=0) | (np.arange(n) < free))
        h = jac[:, used].T @ jac[:, used]
        w, v = np.linalg.eigh(0.5 * (h + h.T))
        blind = w < _NULL * max(float(w.max()), 1e-300)
        inverse = (v[:, ~blind] / w[~blind]) @ v[:, ~blind].T
        step = -inverse @ (jac[:, used].T @ res)
        # The trial's residuals at its own optimum (linearised): at the joint one they hold
        # the very disagreement being tested, and would widen its variance to hide it.
        own = r + dense[..., used] @ step
        rows = max(int(np.count_nonzero(res)) - used.size, 1)
        plain = float(np.sum(own**2)) / rows * np.diag(inverse)[:free]
        full = np.zeros((n, n))
        full[np.ix_(used, used)] = inverse
        moved = eqx.tree_at(lambda b: b.residuals, trial, own)
        robust = np.diag(_covariance.robust(hessian, [moved], free, inverse=full)[0])
        seen = np.sum(v[:free, blind] ** 2, axis=1) < _SEEN
        shifts.append(np.where(seen, step[:free], np.nan))
        variances.append(np.where(seen, np.maximum(plain, robust), np.nan))
    return TrialEstimates(np.asarray(shifts), np.asarray(variances))


@dataclasses.dataclass(frozen=True)
class Disagreement:
    """One parameter the trials disagree about."""

    name: str
    q: float  # Cochran's Q
    dof: int
    p_value: float
    birge: float  # sqrt(Q / dof)
    trials: tuple[str, ...]  # those that determine it
    values: tuple[float, ...]  # each one's estimate (physical units)
    std: tuple[float, ...]


def cochran(shift: np.ndarray, variance: np.ndarray) -> tuple[float, int]:
    """(Q, dof) of per-trial deviations from the joint estimate [trials] (NaN: not counted)."""
    ok = np.isfinite(shift) & np.isfinite(variance) & (variance > 0)
    m = int(np.count_nonzero(ok))
    if m < 2:
        return float("nan"), 0
    return float(np.sum(shift[ok] ** 2 / variance[ok])), m - 1


def disagreements(
    estimates: TrialEstimates,
    names: Sequence[str],
    trial_names: Sequence[str],
    physical: Callable[[int, np.ndarray], tuple[np.ndarray, np.ndarray]],
    alpha: float = ALPHA,
) -> list[Disagreement]:
    """The parameters whose Q exceeds chi^2(m - 1)'s 1 - alpha / (parameters tested) quantile.

    `physical(i, shifts)` maps coordinate i's shifts from the joint optimum [m] to physical
    values and their slope dp/dx [m] (for the warning's numbers)."""
    tested = []
    for i, name in enumerate(names):
        q, dof = cochran(estimates.shift[:, i], estimates.variance[:, i])
        if dof:
            tested.append((i, name, q, dof))
    found = []
    for i, name, q, dof in tested:
        p = float(scipy.stats.chi2(dof).sf(q))
        if p >= alpha / len(tested):
            continue
        ok = np.isfinite(estimates.shift[:, i])
        values, slope = physical(i, estimates.shift[ok, i])
        std = np.abs(slope) * np.sqrt(estimates.variance[ok, i])
        found.append(
            Disagreement(
                name,
                q,
                dof,
                p,
                float(np.sqrt(q / dof)),
                tuple(t for t, k in zip(trial_names, ok, strict=True) if k),
                tuple(map(float, values)),
                tuple(map(float, std)),
            )
        )
    return found


def warning(d: Disagreement) -> str:
    each = ", ".join(
        f"{t} {v:.4g} +- {s:.2g}" for t, v, s in zip(d.trials, d.values, d.std, strict=True)
    )
    return (
        f"the trials disagree about {d.name}: each alone gives {each} (Cochran's Q = {d.q:.3g} "
        f"on {d.dof} dof, p = {d.p_value:.2g}); the joint interval assumes one {d.name} for "
        f"all and would have to widen {d.birge:.2g} times to hold them: the trials may not "
        "share it (a changed rig, temperature, another release)"
    )


def check(hessian: np.ndarray, blocks: Sequence, param, x: np.ndarray, trial_names) -> list:
    """The warnings of a joint fit of several trials (none for one trial)."""
    if len(blocks) < 2 or not param.free:
        return []
    k = len(param.free)
    estimates = trial_estimates(hessian, blocks, k)
    slope = param.jacobian(x[:k])

    def physical(i, shifts):
        values = []
        for s in shifts:
            moved = np.array(x[:k], dtype=np.float64)
            moved[i] += s
            values.append(param.values(moved)[param.free[i]])
        return np.asarray(values), np.full(len(shifts), slope[i])

    found = disagreements(estimates, param.free, trial_names, physical)
    return [warning(d) for d in found]
