"""The constrained solve: an augmented Lagrangian around jaxopt's `ProjectedGradient`.

minimise f(x) subject to g(x) <= 0 and x in X (projection in closed form) by minimising

    L(x; lambda, mu) = f(x) + sum_i (max(0, lambda_i + mu g_i(x))^2 - lambda_i^2) / (2 mu)

over X with FISTA and backtracking; every `inner_maxiter` iterations, or when the inner
residual falls below the tolerance, the multipliers are updated, lambda <- max(0, lambda +
mu g), and mu grows tenfold if the largest violation did not fall by a factor four. The
loop stops when the point is feasible (every g_i <= 0) and stationary (the projected-gradient
residual of L, ||x - P_X(x - grad L)|| per unit step, below `tol`): a KKT point.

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
import jaxopt
import numpy as np
from jaxtyping import Array, Float

from ._checkpoint import fingerprint, read_checkpoint, write_checkpoint
from ._options import Solver
from ._problem import Problem, Static, terms
from ._projection import project_halfspace_box

MU_START, MU_MAX, GROWTH = 10.0, 1e6, 10.0


class Carry(NamedTuple):
    x: Float[Array, " n"]
    state: object  # jaxopt ProxGradState
    multipliers: Float[Array, " m"]
    mu: Float[Array, ""]
    violation: Float[Array, ""]  # largest g_i at the last update
    inner: Float[Array, ""]  # iterations since the last update
    updates: Float[Array, ""]
    best_x: Float[Array, " n"]  # the least violating point seen at an update
    best_violation: Float[Array, ""]
    done: Float[Array, ""]  # feasible and stationary at an update


class Outcome(NamedTuple):
    x: np.ndarray  # the last iterate (feasible when converged)
    best_x: np.ndarray  # the least violating point seen at an update
    iterations: int
    residual: float  # projected-gradient residual of L at the last iterate
    max_violation: float  # largest tightened g_i at x (<= 0: feasible)
    multipliers: dict[str, float]
    mu: float
    updates: int
    converged: bool
    stop: str
    resumed_from: int


def _lagrangian_and_constraints(x, multipliers, mu, problem: Problem, static: Static):
    f, g = terms(x, problem, static)
    shifted = jnp.maximum(multipliers + mu * g, 0.0)
    return f + jnp.sum(shifted**2 - multipliers**2) / (2 * mu), g


def _lagrangian(x, multipliers, mu, problem: Problem, static: Static):
    return _lagrangian_and_constraints(x, multipliers, mu, problem, static)[0]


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


@functools.partial(jax.jit, static_argnames=("static", "tol", "m"))
def _start(x0, problem: Problem, static: Static, tol: float, m: int) -> Carry:
    x0 = project_halfspace_box(x0, problem.a, problem.c, *problem.bounds)
    _, g = terms(x0, problem, static)
    lam, mu = jnp.zeros(m), jnp.asarray(MU_START)
    state = _solver(problem, static, tol).init_state(x0, None, lam, mu)
    v = _violation(g)
    zero = jnp.zeros((), int)
    return Carry(x0, state, lam, mu, v, zero, zero, x0, v, jnp.asarray(False))


def _step(carry: Carry, problem: Problem, static: Static, tol: float, inner_maxiter: int):
    solver = _solver(problem, static, tol)
    x, state = solver.update(carry.x, carry.state, None, carry.multipliers, carry.mu)
    inner = carry.inner + 1
    due = (state.error <= tol) | (inner >= inner_maxiter)

    def update(_):
        # The KKT check at x itself (jaxopt's own residual can fall below tol when its line
        # search runs out): the projected-gradient residual of L, and feasibility.
        grad, g = jax.grad(_lagrangian_and_constraints, has_aux=True)(
            x, carry.multipliers, carry.mu, problem, static
        )
        moved = project_halfspace_box(x - grad, problem.a, problem.c, *problem.bounds)
        v = _violation(g)
        done = (jnp.linalg.norm(moved - x) <= tol) & (v <= 0)
        lam = jnp.maximum(carry.multipliers + carry.mu * g, 0.0)
        slow = v > jnp.maximum(0.25 * carry.violation, 0.0)
        mu = jnp.where(slow & (v > 0), jnp.minimum(GROWTH * carry.mu, MU_MAX), carry.mu)
        better = v < carry.best_violation
        # A new Lagrangian: restart FISTA's momentum (not at the final point).
        fresh = solver.init_state(x, None, lam, mu)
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
            jnp.minimum(v, carry.best_violation),
            done,
        )

    def keep(_):
        return carry._replace(x=x, state=state, inner=inner)

    return jax.lax.cond(due, update, keep, None)


@functools.partial(jax.jit, static_argnames=("static", "tol", "inner_maxiter"))
def _advance(carry: Carry, until, problem: Problem, static: Static, tol, inner_maxiter) -> Carry:
    def going(c):
        return (c.state.iter_num < until) & ~c.done

    return jax.lax.while_loop(going, lambda c: _step(c, problem, static, tol, inner_maxiter), carry)


@functools.partial(jax.jit, static_argnames="static")
def _final(carry: Carry, problem: Problem, static: Static):
    """(residual of L at x with the multipliers in force, g(x))."""
    grad = jax.grad(_lagrangian)(carry.x, carry.multipliers, carry.mu, problem, static)
    moved = project_halfspace_box(carry.x - grad, problem.a, problem.c, *problem.bounds)
    _, g = terms(carry.x, problem, static)
    return jnp.linalg.norm(moved - carry.x), g


def solve(
    x0,
    problem: Problem,
    static: Static,
    options: Solver,
    names: tuple[str, ...],
    progress: Callable[[str], None] | None = None,
) -> Outcome:
    """Run to `options.maxiter` iterations or a KKT point, from a checkpoint when resuming."""
    say = progress or (lambda _: None)
    m, tol = len(names), float(options.tol)
    key = None
    if options.checkpoint is not None:
        key = fingerprint(x0, problem, static, (tol, options.inner_maxiter))
    if options.resume:
        template = jax.eval_shape(
            functools.partial(_start, static=static, tol=tol, m=m), x0, problem
        )
        carry = read_checkpoint(options.checkpoint, template, key)
        say(f"resuming tuning at iteration {int(carry.state.iter_num)} from {options.checkpoint}")
    else:
        carry = _start(x0, problem, static, tol, m)
    resumed_from = int(carry.state.iter_num) if options.resume else 0
    step = options.checkpoint_every if options.checkpoint is not None else options.maxiter
    while (done := int(carry.state.iter_num)) < options.maxiter and not bool(carry.done):
        until = min(options.maxiter, (done // step + 1) * step)
        carry = _advance(carry, jnp.asarray(until), problem, static, tol, options.inner_maxiter)
        # A diverged simulation leaves NaN gains: nothing to resume from, keep the last good one.
        if options.checkpoint is not None and np.all(np.isfinite(np.asarray(carry.x))):
            write_checkpoint(options.checkpoint, carry, key)
            say(
                f"checkpoint: iteration {int(carry.state.iter_num)} of {options.maxiter} "
                f"-> {options.checkpoint}"
            )
    residual, g = (np.asarray(v) for v in _final(carry, problem, static))
    violation = float(np.max(g, initial=-np.inf))
    converged = float(residual) <= tol and violation <= 0
    if converged:
        stop = "converged: feasible and the projected-gradient residual below tol"
    elif not np.all(np.isfinite(np.asarray(carry.x))):
        stop = "diverged: the iterate is not finite"
    else:
        stop = "maxiter"
    return Outcome(
        x=np.asarray(carry.x),
        best_x=np.asarray(carry.best_x),
        iterations=int(carry.state.iter_num),
        residual=float(residual),
        max_violation=violation,
        multipliers=dict(zip(names, np.asarray(carry.multipliers).tolist(), strict=True)),
        mu=float(carry.mu),
        updates=int(carry.updates),
        converged=converged,
        stop=stop,
        resumed_from=resumed_from,
    )
