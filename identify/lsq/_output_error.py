"""Output error by Levenberg-Marquardt: simulate every trial with one parameter set, compare
positions, and fit parameters and nuisance terms at once.

The problem (segments, residuals, nuisance) is `_problem`; the normal equations come from the
segments' Jacobian blocks (`_shooting`); the solver is one compiled loop
(`_levenberg_marquardt`, on optimistix), so a fit is one call into XLA, and fits of equal shapes and friction
model share it (the data, starting values and scales are array leaves, not constants).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._parameters import Parameterisation
from . import _shooting
from ._levenberg_marquardt import levenberg_marquardt
from ._problem import Layout as Layout
from ._problem import TrialProblem as TrialProblem
from ._problem import joint_of as joint_of
from ._problem import residuals as residuals
from ._problem import simulate_problem as simulate_problem
from ._problem import split as split
from ._problem import trial_problem as trial_problem
from ._problem import trial_residuals as trial_residuals

# Where the loop's per-iteration host callback sends (step, cost, damping): one module-level
# callback keeps the compiled solve the same whoever listens. A plain global, not a context
# variable: XLA runs host callbacks on its own threads. With no listener the solve is compiled
# without the callback: a program with one cannot go into JAX's persistent compilation cache
# (which the CLI sets up).
_LISTENERS: list[Callable] = []
TRACES = {"solve": 0}  # times `_solve` was traced (a test asserts equal fits reuse it)


def _tell(step, cost, damping) -> None:
    for listener in _LISTENERS[-1:]:
        listener(int(step), float(cost), float(damping))


@contextlib.contextmanager
def listening(listener: Callable[[int, float, float], None] | None) -> Iterator[None]:
    """Send each Levenberg-Marquardt iteration's (step, cost, damping) to `listener`."""
    _LISTENERS.append(listener or (lambda *_: None))
    try:
        yield
    finally:
        _LISTENERS.pop()


def _count(problems: tuple[TrialProblem, ...]) -> int:
    """Residuals that carry information: weighted samples and continuity gaps."""
    return sum(int(np.count_nonzero(np.asarray(p.weight))) + 2 * (p.segments - 1) for p in problems)


# Most change of a free physical parameter's unconstrained coordinate in one step (log or
# softplus units: some 25 %; `_levenberg_marquardt`'s box trust region). The nuisance (segment
# starts, sensor offsets) is unbounded.
MAX_MOVE = 0.25


def step_bound(param: Parameterisation, n: int, max_move=MAX_MOVE) -> jnp.ndarray:
    """Most move of each of x's n coordinates in one step: `max_move` for the free physical
    ones, none (inf) for the nuisance."""
    k = len(param.free)
    return jnp.concatenate([jnp.full(k, max_move), jnp.full(n - k, jnp.inf)])


@eqx.filter_jit
def _solve(x0, param, problems, groups, layout: Layout, options: tuple, report: bool):
    TRACES["solve"] += 1
    max_steps, xtol, ftol, count, max_move = options  # arrays: traced, one compile for all
    n = x0.shape[0]

    linearise = lambda x: _linearise(x, param, problems, groups, layout)  # noqa: E731
    # No `residual_function`: optimistix only traces it for its shape, and tracing the
    # residuals is tracing every trial's simulation once more (a second of a cold fit).
    return levenberg_marquardt(
        linearise, x0, residuals=count, max_steps=max_steps, xtol=xtol, ftol=ftol,
        progress=_tell if report else None, max_move=step_bound(param, n, max_move),
    )  # fmt: skip


@eqx.filter_jit
def _linearise(x, param, problems, groups, layout: Layout):
    """cost, g, H and the blocks at x. Jitted so that the solver's two uses (the state's shape
    in `init`, the loop body) trace the simulations once: the second is a cache hit."""
    blocks = _shooting.linearise(x, param, problems, groups, layout)
    cost, g, h = _shooting.normal_equations(blocks, x.shape[0])
    return cost, g, h, blocks


@eqx.filter_jit
def _solve_batch(x0s, param, problems, groups, layout: Layout, options: tuple):
    """`_solve` from each row of x0s at once (one `vmap`ed loop); the lowest-cost result and
    every member's cost and convergence."""
    results = jax.vmap(lambda x0: _solve(x0, param, problems, groups, layout, options, False))(x0s)
    cost = jnp.where(jnp.isfinite(results.cost), results.cost, jnp.inf)
    best = jnp.argmin(cost)
    return jax.tree.map(lambda a: a[best], results), results.cost, results.converged


@eqx.filter_jit
def _positions(x, param, problems, groups, layout: Layout, ends: bool = False):
    return _shooting.positions(x, param, problems, groups, layout, ends)


def predict(x, param: Parameterisation, problems, layout: Layout) -> list[np.ndarray]:
    """Each trial's simulated segments [segments, ticks + 1] at x, in one compiled call."""
    out = _positions(jnp.asarray(x), param, tuple(problems), _shooting.groups(problems), layout)
    return [np.asarray(p) for p in out]


def predict_ends(x, param: Parameterisation, problems, layout: Layout) -> list[tuple]:
    """`predict`, with each segment's end velocity [segments] beside its positions."""
    groups = _shooting.groups(problems)
    out = _positions(jnp.asarray(x), param, tuple(problems), groups, layout, True)
    return [(np.asarray(p), np.asarray(v)) for p, v in out]


@dataclasses.dataclass(frozen=True)
class OutputErrorFit:
    """The optimum (in the unconstrained coordinates) and what the covariance needs there.

    `blocks` are the trials' `_shooting.TrialBlocks` (residual rows, Jacobian blocks and the
    simulated segments); `hessian` is J^T J.
    """

    x: np.ndarray
    cost: float
    hessian: np.ndarray
    blocks: tuple
    success: bool
    message: str
    steps: int

    @property
    def residuals(self) -> np.ndarray:
        """Every residual row (samples and gaps; padding rows are zero)."""
        return np.concatenate([np.asarray(b.residuals).ravel() for b in self.blocks])

    def jacobian(self) -> np.ndarray:
        """The dense Jacobian, rows as `residuals` [rows, n]."""
        n = self.x.size
        return np.concatenate([_shooting.dense_rows(b, n)[0].reshape(-1, n) for b in self.blocks])


def _options(problems, max_steps, atol, rtol, max_move) -> tuple:
    max_move = MAX_MOVE if max_move is None else float(max_move)
    values = (int(max_steps), float(atol), float(rtol), float(_count(problems)), max_move)
    return tuple(jnp.asarray(v) for v in values)


def _fit(result, max_steps: int) -> OutputErrorFit:
    success = bool(result.converged)
    steps = int(result.steps)
    if success:
        message = "converged"
    elif steps >= max_steps:
        message = "max steps reached"
    else:
        message = "no step lowers the cost (damping diverged)"
    return OutputErrorFit(
        np.asarray(result.x),
        float(result.cost),
        np.asarray(result.hessian),
        result.aux,
        success,
        message,
        steps,
    )


def fit_output_error_batch(
    x0s,
    param: Parameterisation,
    problems: tuple[TrialProblem, ...],
    layout: Layout,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-3,
    max_steps: int = 100,
    max_move: float | None = None,
) -> tuple[OutputErrorFit, np.ndarray, np.ndarray]:
    """`fit_output_error` from every row of `x0s` [starts, n] in one batched solve: the fit of
    least cost, and each start's final cost and convergence [starts]."""
    problems = tuple(problems)
    result, cost, converged = _solve_batch(
        jnp.asarray(x0s, dtype=jnp.float64), param, problems, _shooting.groups(problems), layout,
        _options(problems, max_steps, atol, rtol, max_move),
    )  # fmt: skip
    return _fit(result, max_steps), np.asarray(cost), np.asarray(converged)


def fit_output_error(
    x0,
    param: Parameterisation,
    problems: tuple[TrialProblem, ...],
    layout: Layout,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-3,
    max_steps: int = 100,
    max_move: float | None = None,
) -> OutputErrorFit:
    """Levenberg-Marquardt from `x0` (physical then nuisance, unconstrained).

    Stops when a step lowers the cost by less than `rtol` of it, or moves every coordinate by
    less than `atol` of its conditional standard deviation. No step moves a physical
    coordinate by more than `max_move` (None: `MAX_MOVE`; inf: unbounded). Fits that differ only in these
    options, the data or the start share one compiled solve.
    """
    problems = tuple(problems)
    result = _solve(
        jnp.asarray(x0, dtype=jnp.float64), param, problems, _shooting.groups(problems), layout,
        _options(problems, max_steps, atol, rtol, max_move), bool(_LISTENERS),
    )  # fmt: skip
    return _fit(result, max_steps)
