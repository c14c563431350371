"""Residual bootstrap of the output-error fit: intervals that hold where the linearisation does
not (stick-slip fits).

The Gauss-Newton and HAC covariances (`_covariance`) describe the least-squares estimate to
first order. A joint that sticks exactly (set-valued Coulomb friction) makes the cost
non-smooth, and the nonlinear least-squares estimate can then carry a bias and scatter more
than the linearisation says, so intervals centred on the estimate miss the truth. (On the
synthetic Stribeck chirp plus free swing of the acceptance sweep that was the integrator's
washboard, gone since reversals are located within a step: the HAC intervals now cover 96 %.
The bootstrap stays for data whose residual structure the linearisation misdescribes.)

The bootstrap measures both on the fitted model itself. For b = 1..B it builds synthetic
trials, the fitted model's simulated output plus a moving-block resample of that trial's
residuals (Kunsch, 1989), refits them with the same estimator as the main fit (its start,
solver and restarts), and reports, per free parameter,

- the bootstrap standard deviation of the refits theta*_b,
- the bias estimate mean(theta*) - theta_hat, and the bias-corrected estimate
  theta_hat - bias,
- the basic bootstrap interval [2 theta_hat - q97.5(theta*), 2 theta_hat - q2.5(theta*)]
  (Davison and Hinkley, 1997, eq. 5.6), which carries the bias correction. It is taken in
  the fit's unconstrained coordinates (log for positive parameters, logistic within bounds)
  and mapped back, so it stays inside the parameter's domain.

The simulated output is each trial simulated whole (from its fitted initial state, plus its
fitted sensor offset), not the fit's shooting segments: those end a little away from where the
next begins (the continuity gaps are penalties, balanced at the optimum against the data's
residuals), so a world made of them is not one of the model's own trajectories, and its refits
move off theta_hat by as much as a standard deviation (measured on a smooth viscous chirp). The
residuals resampled are the shooting fit's, and each replicate's segments start, as the
main fit's do, at its own smoothed states (`_data.local_states`).

The blocks keep the residuals' autocorrelation (encoder quantisation stays constant for
hundreds of samples while the joint moves slowly): each trial's block length is the HAC
bandwidth `_covariance.robust` chose for it, or a length given (`identify(...,
bootstrap_block=)`). Where the information sits in a small part of a trial (breakaways and
stops of a stick-slip fit), structure there can be longer than the whole-trial bandwidth says:
on one synthetic seed, blocks of 1 s instead of 12-28 samples widened the `stribeck_velocity`
spread from 0.14 % to 0.9 %. Residuals are centred and scaled by sqrt(m / (m - n)) (m
residuals, n fitted coordinates), as least-squares residuals are smaller than the errors by
that factor.

Each refit starts where the main fit started (the equation-error values), not at the optimum:
the stick-slip cost has local minima close by (on the synthetic chirp plus swing, refits of a
replicate started at theta_hat stayed within noise of it, while from the main fit's start half
of them ended 1 % higher in `stribeck_velocity`, 0.1 % lower in `coulomb`, the very offsets the
main fits show against the truth; measured with shooting segments as the world), so a refit
from the optimum measures a different, better placed estimator and misses both the bias and
the scatter.

A refit that ends above the cost of the point that made its data (theta_hat and the world's
own states: -e* are its residuals) has missed the least-squares estimate, in a far local
minimum; the main fit's own optimum is below the truth's cost (on the synthetic chirp plus
swing, by chi^2 400), so such a refit is restarted at theta_hat and the lower kept (counted
in `restarted_at_estimate`; `above_truth` counts those still above).

The refits run side by side: the Levenberg-Marquardt loop is `vmap`ped over replicates (the
measured positions and starts are the batched leaves), in chunks of a fixed size so one
compiled solve serves every chunk, padding included.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._data import TrialData, local_states
from .._parameters import Parameterisation
from . import _multistart, _problem, _shooting
from ._levenberg_marquardt import levenberg_marquardt
from ._output_error import _count, predict, split, step_bound
from ._problem import Layout, TrialProblem, _segment, trial_problem

CHUNK = 8  # replicates refitted side by side in one compiled call


@dataclasses.dataclass(frozen=True)
class BootstrapResult:
    """The refits of B synthetic data sets, and what is reported from them."""

    names: tuple[str, ...]  # free physical parameters
    estimate: np.ndarray  # theta_hat, unconstrained [free]
    replicates: np.ndarray  # theta*_b, unconstrained [B, free] (failed refits dropped)
    values: Callable[[np.ndarray], dict[str, float]]  # unconstrained -> physical
    block_lengths: tuple[int, ...]  # per trial [samples]
    seed: int
    failed: int  # refits whose cost was not finite (left out)
    unconverged: int  # refits that stopped at the iteration limit (kept)
    from_estimate: int = 0  # refits restarted at theta_hat (worse than their own truth)
    above_truth: int = 0  # of those, refits still worse than their truth (kept)

    def physical(self) -> np.ndarray:
        """theta*_b in physical units [B, free]."""
        return np.array([[self.values(r)[n] for n in self.names] for r in self.replicates])

    def summary(self) -> dict[str, dict]:
        """name -> {std, bias, corrected, ci95} in physical units."""
        hat = self.values(self.estimate)
        star = self.physical()
        low_q, high_q = np.quantile(self.replicates, [0.975, 0.025], axis=0)
        lo = self.values(2 * self.estimate - low_q)
        hi = self.values(2 * self.estimate - high_q)
        out = {}
        for i, n in enumerate(self.names):
            bias = float(np.mean(star[:, i]) - hat[n])
            out[n] = {
                "std": float(np.std(star[:, i], ddof=1)),
                "bias": bias,
                "corrected": hat[n] - bias,
                "ci95": [lo[n], hi[n]],
            }
        return out

    def document(self) -> dict:
        """What MODEL.json's `uncertainty.bootstrap` says of the resampling."""
        return {
            "method": "residual moving-block bootstrap, refits from the main fit's start with its restarts; basic "
            "interval 2 theta_hat - q(theta*) in the unconstrained coordinates",
            "replicates": int(self.replicates.shape[0]),
            "failed": self.failed,
            "unconverged": self.unconverged,
            "restarted_at_estimate": self.from_estimate,
            "above_truth": self.above_truth,
            "seed": self.seed,
            "block_length": list(self.block_lengths),
        }


def moving_blocks(e: Float[np.ndarray, " n"], block: int, rng: np.random.Generator) -> np.ndarray:
    """A moving-block resample of the series e [n]: blocks of `block` consecutive samples
    from uniformly drawn starts, laid end to end and cut to n."""
    n = e.shape[0]
    block = int(min(max(block, 1), n))
    count = math.ceil(n / block)
    starts = rng.integers(0, n - block + 1, size=count)
    index = (starts[:, None] + np.arange(block)[None, :]).ravel()[:n]
    return e[index]


def _time_order(rows: np.ndarray) -> np.ndarray:
    """Overlapping segment rows [S, L + 1] into the trial's samples [S L + 1]."""
    return np.concatenate([rows[:, :-1].ravel(), rows[-1, -1:]])


def residuals(x, param: Parameterisation, problems, layout: Layout) -> list[np.ndarray]:
    """Per trial, measured - fitted (shooting segments, sensor offset) in time order [samples]."""
    _, parts = split(np.asarray(x), param, layout)
    out = []
    for p, rows, z in zip(problems, predict(x, param, problems, layout), parts, strict=True):
        n = int(np.count_nonzero(_time_order(np.asarray(p.weight))))
        # Time order takes a boundary sample from the next segment's start, as the fit does.
        out.append(_time_order(np.asarray(p.measured) - rows - _offset(p, z))[:n])
    return out


def _offset(p: TrialProblem, z) -> float:
    return float(jax.tree.map(np.asarray, p).nuisance(np.asarray(z))["position_offset"])


def simulated(x, param, problems, layout: Layout, data: Sequence[TrialData]) -> list[np.ndarray]:
    """Each trial simulated whole at x from its fitted initial state, offset added [samples]."""
    _, parts = split(np.asarray(x), param, layout)
    whole = []
    for t, p, z in zip(data, problems, parts, strict=True):
        nuisance = jax.tree.map(np.asarray, p).nuisance(np.asarray(z))
        initial = (float(nuisance["initial_position"][0]), float(nuisance["initial_velocity"][0]))
        states = (np.asarray(t.position), np.zeros(len(t)))
        whole.append(
            trial_problem(t, noise=float(p.noise), states=states, initial=initial,
                          segment_ticks=None)
        )  # fmt: skip
    k = len(param.free)
    single = dataclasses.replace(layout, sizes=tuple(q.nuisance_size for q in whole))
    x_single = np.concatenate([np.asarray(x)[:k], np.zeros(sum(single.sizes))])
    rows = predict(x_single, param, whole, single)
    return [
        r[0, : len(t)] + _offset(p, z)
        for r, t, p, z in zip(rows, data, problems, parts, strict=True)
    ]


def replicate(
    truth: Sequence[np.ndarray],
    errors: Sequence[np.ndarray],
    problems: Sequence[TrialProblem],
    data: Sequence[TrialData],
    block_lengths: Sequence[int],
    scale: float,
    rng: np.random.Generator,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
    """One synthetic data set: per trial (measured rows [S, L + 1], segment start positions
    and velocities [S]) of truth + a scaled, centred block resample of the errors."""
    out = []
    for y, e, p, t, block in zip(truth, errors, problems, data, block_lengths, strict=True):
        segments, width = p.measured.shape
        ticks = width - 1
        position = y + moving_blocks(scale * (e - e.mean()), block, rng)
        flat = np.zeros(segments * ticks + 1)
        flat[: position.size] = position
        q, dq = local_states(position, t.sample_period)
        starts = np.arange(segments) * ticks
        out.append((_segment(flat, segments, ticks), q[starts], dq[starts]))
    return tuple(out)


def truth_cost(data, truth: Sequence[np.ndarray], problems) -> float:
    """r^T r / 2 of a replicate at the point that made it (theta_hat, the world's own starts:
    no continuity gaps), in noise units: a least-squares refit can only be lower."""
    cost = 0.0
    for (rows, _, _), y, p in zip(data, truth, problems, strict=True):
        error = _time_order(rows)[: y.size] - y
        cost += 0.5 * float(np.sum(np.square(error / float(p.noise))))
    return cost


@eqx.filter_jit
def _solve_batch(x0, measured, param, problems, groups, layout: Layout, options: tuple):
    """Levenberg-Marquardt from each x0 [C, n] on each replicate's measured rows."""
    max_steps, xtol, ftol, count = options
    n = x0.shape[-1]

    def one(x0, measured):
        ps = tuple(
            dataclasses.replace(p, measured=m, start_position=q, start_velocity=v)
            for p, (m, q, v) in zip(problems, measured, strict=True)
        )

        def linearise(x):
            blocks = _shooting.linearise(x, param, ps, groups, layout)
            cost, g, h = _shooting.normal_equations(blocks, n)
            return cost, g, h, None

        r = levenberg_marquardt(
            linearise, x0, residuals=count, max_steps=max_steps, xtol=xtol, ftol=ftol,
            max_move=step_bound(param, n),  # bounded steps, as the main fit's
            residual_function=lambda x: _problem.residuals(x, param, ps, layout),
        )  # fmt: skip
        return r.x, r.cost, r.converged

    return jax.vmap(one)(x0, measured)


@dataclasses.dataclass(frozen=True)
class _Fits:
    x: np.ndarray  # [B, n]
    cost: np.ndarray  # [B]
    converged: np.ndarray  # [B]


def _solver(param, problems, layout, *, rtol, atol, max_steps, chunk):
    """solve(starts [m, n], data [m] of `replicate`s) -> _Fits, in chunks of `chunk`."""
    problems = tuple(problems)
    groups = _shooting.groups(problems)
    options = (int(max_steps), float(atol), float(rtol), _count(problems))

    def solve(starts: np.ndarray, data: Sequence[tuple[np.ndarray, ...]]) -> _Fits:
        m = starts.shape[0]
        xs, costs, ok = [], [], []
        for first in range(0, m, chunk):
            take = list(range(first, min(first + chunk, m)))
            take += [take[-1]] * (chunk - len(take))  # pad: one compiled shape
            x0 = jnp.asarray(starts[take])
            rows = tuple(
                tuple(jnp.asarray(np.stack([data[i][t][j] for i in take])) for j in range(3))
                for t in range(len(problems))
            )
            x, cost, converged = _solve_batch(x0, rows, param, problems, groups, layout, options)
            real = min(chunk, m - first)
            xs.append(np.asarray(x)[:real])
            costs.append(np.asarray(cost)[:real])
            ok.append(np.asarray(converged)[:real])
        return _Fits(np.concatenate(xs), np.concatenate(costs), np.concatenate(ok))

    return solve


def _descend(solve, fits: _Fits, data, param, names, gain: float = 1e-6) -> _Fits:
    """`_multistart.descend` for every replicate at once: each round restarts every replicate
    still improving from its best optimum moved by each factor, and keeps the lowest cost
    (if lower by more than `gain` of it)."""
    x, cost, ok = fits.x.copy(), fits.cost.copy(), fits.converged.copy()
    active = np.arange(x.shape[0])
    for _ in range(_multistart.ROUNDS):
        if active.size == 0:
            break
        moves = [(n, f) for n in names for f in _multistart.FACTORS]
        starts = np.array(
            [_multistart.shifted(param, x[b], n, f) for n, f in moves for b in active]
        )
        tried = solve(starts, [data[b] for _ in moves for b in active])
        costs = np.where(np.isfinite(tried.cost), tried.cost, np.inf).reshape(len(moves), -1)
        pick = np.argmin(costs, axis=0)
        best = costs[pick, np.arange(active.size)]
        better = best < cost[active] - gain * np.abs(cost[active])
        for j in np.flatnonzero(better):
            row = pick[j] * active.size + j
            b = active[j]
            x[b], cost[b], ok[b] = tried.x[row], tried.cost[row], tried.converged[row]
        active = active[better]
    return _Fits(x, cost, ok)


def bootstrap(
    x: Float[Array, " n"],
    param: Parameterisation,
    problems: Sequence[TrialProblem],
    layout: Layout,
    data: Sequence[TrialData],
    *,
    replicates: int,
    block_lengths: Sequence[int],
    seed: int = 0,
    rtol: float,
    atol: float,
    max_steps: int,
    start: np.ndarray | None = None,
    restarts: bool = True,
    chunk: int = CHUNK,
    progress: Callable[[int, int], None] | None = None,
) -> BootstrapResult:
    """Refit `replicates` residual-bootstrap data sets from the optimum x.

    Args:
        x: the optimum, unconstrained (free physical, then nuisance) [n].
        param, problems, layout: the fit's problem (`identify.ModelFit.problem`).
        data: the trials fitted, as the problems lay them out.
        replicates: B, the number of synthetic data sets.
        block_lengths: per trial, the moving-block length [samples].
        seed: of the resampling.
        rtol, atol, max_steps: the main fit's Levenberg-Marquardt tolerances.
        start: where each refit starts [n]: the main fit's own start, so that each refit is
            the same estimator (default x, the optimum; see the module note).
        restarts: restart along `_multistart.WASHBOARD` as the main fit does.
        chunk: replicates per compiled, vmapped solve.
        progress: called with (refits done, replicates).
    """
    x = np.asarray(x, dtype=np.float64)
    start = x if start is None else np.asarray(start, dtype=np.float64)
    chunk = max(1, min(chunk, replicates))
    rng = np.random.default_rng(seed)
    errors = residuals(x, param, problems, layout)
    truth = simulated(x, param, problems, layout, data)
    for i, y in enumerate(truth):
        if not np.all(np.isfinite(y)):  # diverged simulated whole: keep the shooting segments
            truth[i] = np.asarray(data[i].position) - errors[i]
    m = sum(e.size for e in errors)
    scale = math.sqrt(m / max(m - x.size, 1))
    sets = [
        replicate(truth, errors, problems, data, block_lengths, scale, rng)
        for _ in range(replicates)
    ]
    solve = _solver(param, problems, layout, rtol=rtol, atol=atol, max_steps=max_steps, chunk=chunk)
    washboard = [n for n in _multistart.WASHBOARD if n in param.free] if restarts else []
    parts, from_estimate, above = [], 0, 0
    for first in range(0, replicates, chunk):
        block = sets[first : first + chunk]
        fits = solve(np.repeat(start[None], len(block), axis=0), block)
        if washboard:
            fits = _descend(solve, fits, block, param, washboard)
        # A refit worse than the point that made its data missed the least-squares estimate
        # (a far local minimum: the main fit's own cost is below the truth's); restart it
        # there, at theta_hat, and keep the lower.
        floor = np.array([truth_cost(d, truth, problems) for d in block])
        worse = np.flatnonzero(~(fits.cost <= floor * (1 + 1e-9)))
        if worse.size:
            again = solve(np.repeat(x[None], worse.size, axis=0), [block[i] for i in worse])
            for j, i in enumerate(worse):
                if again.cost[j] < fits.cost[i]:
                    fits.x[i], fits.cost[i] = again.x[j], again.cost[j]
                    fits.converged[i] = again.converged[j]
            from_estimate += worse.size
            above += int(np.count_nonzero(~(fits.cost[worse] <= floor[worse] * (1 + 1e-9))))
        parts.append(fits)
        if progress is not None:
            progress(first + len(block), replicates)
    cost = np.concatenate([f.cost for f in parts])
    finite = np.isfinite(cost)
    k = len(param.free)
    return BootstrapResult(
        names=param.free,
        estimate=x[:k],
        replicates=np.concatenate([f.x for f in parts])[finite, :k],
        values=param.values,
        block_lengths=tuple(int(b) for b in block_lengths),
        seed=int(seed),
        failed=int(np.count_nonzero(~finite)),
        unconverged=int(np.count_nonzero(~np.concatenate([f.converged for f in parts])[finite])),
        from_estimate=from_estimate,
        above_truth=above,
    )
