"""The constrained solve: an augmented Lagrangian around jaxopt's `ProjectedGradient`.

minimise f(x) subject to g(x) <= 0 and x in X (projection in closed form) by minimising

    L(x; lambda, mu) = f(x) + sum_i (max(0, lambda_i + mu g_i(x))^2 - lambda_i^2) / (2 mu)

over X with FISTA and backtracking; every `inner_maxiter` iterations, or when the inner
residual falls below the tolerance, the multipliers are updated, lambda <- max(0, lambda +
mu g) (kept below `LAMBDA_MAX`), and mu grows tenfold (to `MU_MAX`) if the largest violation
did not fall by a factor four.

The run starts feasible where it can: when the start (the baseline) misses a constraint, the
point where the segment from the box's lower corner (no gains: no torque, the plant's own
damping) to the start crosses into the feasible set (bisection), with lambda = 0. Starting
outside, the early violations (a torque peak twice the limit, say) drive mu g, and with it
lambda, to 1e5..1e6 in a few updates; the penalty of a constraint that then holds with room to
spare still pushes with lambda_i grad g_i, and the box's lower corner (kp = kd = 0) became a
stationary point of L with a projected-gradient residual of exactly 0 that the old test took
for a KKT point.

The loop stops at a KKT point of the problem itself (the PHR test): feasible (every g_i <=
`FEASIBILITY`), complementary (|max(g_i, -lambda_i / mu)| <= tol: no multiplier left on a
constraint that holds with room) and stationary (the projected-gradient residual of L, ||x -
P_X(x - grad L)|| per unit step, below `tol`).

The loop is one compiled body; it runs in jitted stretches cut where a checkpoint is due
(the iterate, solver state, multipliers and the best point so far are written atomically),
so cutting and resuming change no bit of the iterates.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._checkpoint import fingerprint, read_checkpoint, write_checkpoint
from ._jaxopt import jaxopt
from ._options import Solver
from ._problem import Problem, Static, terms
from ._projection import project_halfspace_box

MU_START, MU_MAX, GROWTH = 10.0, 1e4, 10.0
# f is 1 at the start and every g_i is of order one: multipliers far above these are the
# penalty's runaway, not a constraint's price.
LAMBDA_MAX = 1e4
# g_i is tightened by the problem's SLACK (1e-3); half of it still leaves the limit inside.
FEASIBILITY = 5e-4
BISECTIONS = 12  # of the feasible start: 2^-12 of the way


class Carry(NamedTuple):
    x: Float[Array, " n"]
    state: object  # jaxopt ProxGradState
    multipliers: Float[Array, " m"]
    mu: Float[Array, ""]
    violation: Float[Array, ""]  # largest g_i at the last update
    inner: Float[Array, ""]  # iterations since the last update
    updates: Float[Array, ""]
    best_x: Float[Array, " n"]  # the feasible point of least f seen at an update, else the
    best_violation: Float[Array, ""]  # least violating one
    best_objective: Float[Array, ""]
    origin: Float[Array, " n"]  # where the iterates began
    objective: Float[Array, ""]  # f at the last update (for progress reports)
    value: Float[Array, ""]  # L(x) under the multipliers in force (the monotone guard)
    done: Float[Array, ""]  # a KKT point at an update


class Progress(NamedTuple):
    """What a progress callback hears after each iteration (or a checkpoint or resume note)."""

    iteration: int
    maxiter: int
    objective: float  # the task's objective (its units) at the last multiplier update
    violation: float  # the largest dimensionless g_i there (<= 0: every constraint holds)
    note: str | None = None  # a line worth keeping (checkpoint written or read)


class Outcome(NamedTuple):
    x: np.ndarray  # the last iterate (feasible when converged)
    best_x: np.ndarray  # the feasible point of least f seen (else the least violating)
    start: np.ndarray  # where the iterates began (the feasible start, or the projected x0)
    iterations: int
    residual: float  # projected-gradient residual of L at the last iterate
    complementarity: float  # max_i |max(g_i, -lambda_i / mu)| at the last iterate
    max_violation: float  # largest tightened g_i at x (<= 0: feasible)
    multipliers: dict[str, float]
    mu: float
    updates: int
    converged: bool
    stop: str
    resumed_from: int


def _augmented(f, g, multipliers, mu):
    shifted = jnp.maximum(multipliers + mu * g, 0.0)
    return f + jnp.sum(shifted**2 - multipliers**2) / (2 * mu)


def _lagrangian_and_terms(x, multipliers, mu, problem: Problem, static: Static):
    f, g = terms(x, problem, static)
    return _augmented(f, g, multipliers, mu), (f, g)


def _lagrangian(x, multipliers, mu, problem: Problem, static: Static):
    return _lagrangian_and_terms(x, multipliers, mu, problem, static)[0]


def _solver(problem: Problem, static: Static, tol: float):
    return jaxopt.ProjectedGradient(
        fun=functools.partial(_lagrangian, problem=problem, static=static),
        projection=lambda x, _: project_halfspace_box(x, problem.a, problem.c, *problem.bounds),
        tol=tol,
        # FISTA: its own residual is the extrapolated point's, so the multiplier update
        # checks KKT at the iterate itself (`_step`).
    )


def _violation(g):
    return jnp.max(g, initial=-jnp.inf) if g.shape[0] else jnp.asarray(-jnp.inf)


def _complementarity(g, multipliers, mu):
    """max_i |max(g_i, -lambda_i / mu)|: 0 at a KKT point (g_i = 0 where lambda_i > 0)."""
    return jnp.max(jnp.abs(jnp.maximum(g, -multipliers / mu)), initial=0.0)


def feasible_start(x0, problem: Problem, static: Static):
    """x0 when it meets every constraint; else the first feasible point on the segment from
    the box's lower corner to x0 (bisection), when the corner is feasible; else x0."""
    corner = problem.bounds[0]

    def feasible(x):
        return _violation(terms(x, problem, static)[1]) <= 0

    def bisect(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        ok = feasible(corner + mid * (x0 - corner))
        return jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)

    def search(_):
        lo, _ = jax.lax.fori_loop(0, BISECTIONS, bisect, (jnp.zeros(()), jnp.ones(())))
        return corner + lo * (x0 - corner)

    usable = ~feasible(x0) & feasible(corner)
    return jax.lax.cond(usable, search, lambda _: x0, None)


@functools.partial(jax.jit, static_argnames="static")
def first_point(x0, problem: Problem, static: Static):
    """Where the iterates begin: x0 projected onto X, then `feasible_start`."""
    x0 = project_halfspace_box(x0, problem.a, problem.c, *problem.bounds)
    return feasible_start(x0, problem, static)


@functools.partial(jax.jit, static_argnames=("static", "tol", "m"))
def _start(x0, problem: Problem, static: Static, tol: float, m: int) -> Carry:
    """The carry at x0, the point `first_point` gave: its bisection is that program's, run
    once (the tuner calls it first for the curvature), not traced and compiled again here."""
    f, g = terms(x0, problem, static)
    lam, mu = jnp.zeros(m), jnp.asarray(MU_START)
    state = _solver(problem, static, tol).init_state(x0, None, lam, mu)
    v = _violation(g)
    zero = jnp.zeros((), int)
    best_f = jnp.where(v <= FEASIBILITY, f, jnp.inf)
    value = _augmented(f, g, lam, mu)
    return Carry(x0, state, lam, mu, v, zero, zero, x0, v, best_f, x0, f, value, jnp.asarray(False))


def _step(carry: Carry, problem: Problem, static: Static, tol: float, inner_maxiter: int):
    solver = _solver(problem, static, tol)
    x, state = solver.update(carry.x, carry.state, None, carry.multipliers, carry.mu)
    # Monotone: jaxopt takes a step whose line search ran out, and FISTA's momentum may
    # carry the iterate past a ridge (onto the no-gain plateau, say). A step that raises L is
    # refused: back to x, momentum dropped, a tenth of the step.
    value = _lagrangian(x, carry.multipliers, carry.mu, problem, static)
    accept = value <= carry.value
    retry = solver.init_state(carry.x, None, carry.multipliers, carry.mu)
    retry = retry._replace(iter_num=state.iter_num, stepsize=0.1 * state.stepsize)
    x = jnp.where(accept, x, carry.x)
    state = jax.tree.map(lambda a, b: jnp.where(accept, a, b), state, retry)
    value = jnp.where(accept, value, carry.value)
    inner = carry.inner + 1
    due = (state.error <= tol) | (inner >= inner_maxiter)

    def update(_):
        # The KKT check at x itself (jaxopt's own residual can fall below tol when its line
        # search runs out): the projected-gradient residual of L, and feasibility.
        grad, (f, g) = jax.grad(_lagrangian_and_terms, has_aux=True)(
            x, carry.multipliers, carry.mu, problem, static
        )
        moved = project_halfspace_box(x - grad, problem.a, problem.c, *problem.bounds)
        v = _violation(g)
        done = (
            (jnp.linalg.norm(moved - x) <= tol)
            & (v <= FEASIBILITY)
            & (_complementarity(g, carry.multipliers, carry.mu) <= tol)
            & jnp.any(grad != 0)  # a plateau (see `solve`) is no KKT point
        )
        lam = jnp.clip(carry.multipliers + carry.mu * g, 0.0, LAMBDA_MAX)
        slow = v > jnp.maximum(0.25 * carry.violation, 0.0)
        mu = jnp.where(slow & (v > 0), jnp.minimum(GROWTH * carry.mu, MU_MAX), carry.mu)
        feasible = v <= FEASIBILITY
        have_feasible = jnp.isfinite(carry.best_objective)
        better = jnp.where(
            feasible, f < carry.best_objective, ~have_feasible & (v < carry.best_violation)
        )
        # A new Lagrangian: restart FISTA's momentum (not at the final point).
        fresh = solver.init_state(x, None, lam, mu)._replace(stepsize=state.stepsize)
        new_state = jax.tree.map(lambda a, b: jnp.where(done, a, b), state, fresh)
        new_state = new_state._replace(iter_num=state.iter_num)
        return Carry(
            x,
            new_state,
            jnp.where(done, carry.multipliers, lam),
            jnp.where(done, carry.mu, mu),
            v,
            jnp.zeros((), int),
            carry.updates + 1,
            jnp.where(better, x, carry.best_x),
            jnp.where(better, v, carry.best_violation),
            jnp.where(better & feasible, f, carry.best_objective),
            carry.origin,
            f,
            jnp.where(done, value, _augmented(f, g, lam, mu)),
            done,
        )

    def keep(_):
        return carry._replace(x=x, state=state, inner=inner, value=value)

    return jax.lax.cond(due, update, keep, None)


@functools.partial(jax.jit, static_argnames=("static", "tol", "inner_maxiter"))
def _advance(carry: Carry, until, problem: Problem, static: Static, tol, inner_maxiter) -> Carry:
    def going(c):
        return (c.state.iter_num < until) & ~c.done

    return jax.lax.while_loop(going, lambda c: _step(c, problem, static, tol, inner_maxiter), carry)


@functools.partial(jax.jit, static_argnames="static")
def _final(carry: Carry, problem: Problem, static: Static):
    """(residual of L at x with the multipliers in force, complementarity, g(x), |grad f|).

    grad L and grad f from one forward pass and its pullback, not two gradients (each its
    own forward pass to compile): 8.8 -> 7.8 CPU s of compile on a small tuning, same bits."""
    (_, g), pullback = jax.vjp(lambda x: terms(x, problem, static), carry.x)
    one = jnp.ones((), g.dtype)
    # dL/df = 1 and dL/dg = max(lambda + mu g, 0) (`_augmented`).
    (grad,) = pullback((one, jnp.maximum(carry.multipliers + carry.mu * g, 0.0)))
    (grad_f,) = pullback((one, jnp.zeros_like(g)))
    moved = project_halfspace_box(carry.x - grad, problem.a, problem.c, *problem.bounds)
    complementarity = _complementarity(g, carry.multipliers, carry.mu)
    slope = jnp.linalg.norm(grad_f)
    return jnp.linalg.norm(moved - carry.x), complementarity, g, slope


def solve(
    x0,
    problem: Problem,
    static: Static,
    options: Solver,
    names: tuple[str, ...],
    progress: Callable[[Progress], None] | None = None,
) -> Outcome:
    """Run to `options.maxiter` iterations or a KKT point, from a checkpoint when resuming;
    `progress` hears each iteration (jitted stretches of one iteration when it is given)."""
    m, tol = len(names), float(options.tol)
    key = None
    if options.checkpoint is not None:
        key = fingerprint(x0, problem, static, (tol, options.inner_maxiter))

    def say(carry: Carry, note: str | None = None) -> None:
        if progress is not None:
            objective = float(carry.objective * problem.reference)
            violation = float(carry.violation)
            progress(
                Progress(int(carry.state.iter_num), options.maxiter, objective, violation, note)
            )

    if options.resume:
        template = jax.eval_shape(
            functools.partial(_start, static=static, tol=tol, m=m), x0, problem
        )
        carry = read_checkpoint(options.checkpoint, template, key)
        say(
            carry,
            f"resuming tuning at iteration {int(carry.state.iter_num)} from {options.checkpoint}",
        )
    else:
        # The passivity polyhedron is convex and holds the corner: the segment stays inside X.
        carry = _start(first_point(x0, problem, static), problem, static, tol, m)
    resumed_from = int(carry.state.iter_num) if options.resume else 0
    every = options.checkpoint_every if options.checkpoint is not None else options.maxiter
    step = 1 if progress is not None else every
    while (done := int(carry.state.iter_num)) < options.maxiter and not bool(carry.done):
        until = min(options.maxiter, (done // step + 1) * step)
        carry = _advance(carry, jnp.asarray(until), problem, static, tol, options.inner_maxiter)
        reached = int(carry.state.iter_num)
        due = reached // every > done // every or reached >= options.maxiter or bool(carry.done)
        # A diverged simulation leaves NaN gains: nothing to resume from, keep the last good one.
        note = None
        if options.checkpoint is not None and due and np.all(np.isfinite(np.asarray(carry.x))):
            write_checkpoint(options.checkpoint, carry, key)
            note = f"checkpoint: iteration {reached} of {options.maxiter} -> {options.checkpoint}"
        say(carry, note)
    residual, complementarity, g, slope = (np.asarray(v) for v in _final(carry, problem, static))
    violation = float(np.max(g, initial=-np.inf))
    # An objective that does not change at all with the gains (the joint sticks: every
    # command stays below the breakaway friction) is a plateau, not a minimum.
    flat = float(slope) == 0.0
    converged = not flat and (
        float(residual) <= tol and violation <= FEASIBILITY and float(complementarity) <= tol
    )
    if flat:
        stop = (
            "flat: the objective does not change with the gains here (a joint that does not "
            "move, its command below the breakaway friction?)"
        )
    elif converged:
        stop = (
            "converged: a KKT point (feasible, complementary, projected-gradient residual "
            "below tol)"
        )
    elif not np.all(np.isfinite(np.asarray(carry.x))):
        stop = "diverged: the iterate is not finite"
    else:
        stop = "maxiter"
    return Outcome(
        x=np.asarray(carry.x),
        best_x=np.asarray(carry.best_x),
        start=np.asarray(carry.origin),
        iterations=int(carry.state.iter_num),
        residual=float(residual),
        complementarity=float(complementarity),
        max_violation=violation,
        multipliers=dict(zip(names, np.asarray(carry.multipliers).tolist(), strict=True)),
        mu=float(carry.mu),
        updates=int(carry.updates),
        converged=converged,
        stop=stop,
        resumed_from=resumed_from,
    )
