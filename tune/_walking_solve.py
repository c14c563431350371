"""The walking task's solve: `tune.tune(leg_joints, WalkingTask(...))` -> `TunedGains`.

The problem (20 scaled parameters, each (K_p, K_d) pair inside its passive half-space, the RMS
angle error, the stability penalty, the central-difference gradient) is `tune._walking`'s;
here jaxopt's `ProjectedGradient` (no momentum, backtracking on the loss itself) takes the
steps, run eagerly around two compiled functions (one walk, and the batch of 2 x 20); a step
that raises the loss (jaxopt accepts one when its line search runs out, and resets the step
size) is refused and the step halved, so the tuned loss is never above the start's. Each
iteration: 40 walks for the gradient, up to `maxls` + 2 single walks.

Checkpoints as `tune.tune`'s other tasks (`Solver.checkpoint`, `checkpoint_every`, `resume`;
`tune._checkpoint`): the iterate, jaxopt's state, the objective history and the refusal count,
under a fingerprint of the problem; the run continues with the iterates an uninterrupted one
takes (the walks are deterministic: the same compiled programs on the same inputs).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from diffsim import leg

from ._checkpoint import AnyLength, fingerprint, read_checkpoint, write_checkpoint
from ._jaxopt import jaxopt
from ._options import Constraints, Solver, default_margin
from ._result import TunedGains, WalkingDetails
from ._solver import Progress
from ._walking import (
    _radii,
    _space,
    _with_gradient,
    central_difference_gradient,
    named_gains,
    performance,
    walking_constraints,
    walking_errors,
    walking_start,
)
from ._walking_task import WalkingTask

MAX_REJECTED = 6  # consecutive refused steps that end the solve
MIN_STEPSIZE = 1e-6  # a line search below this ends the solve
METHOD = "jaxopt.ProjectedGradient (no momentum, backtracking), central-difference gradient"
OBJECTIVE = "RMS knee and ankle angle error [rad] (both joints pooled)"


class Carry(NamedTuple):
    """What a checkpoint holds: where the solve is and how it got there."""

    x: Float[Array, " 20"]  # the last accepted iterate (scaled coordinates)
    state: Any  # jaxopt ProxGradState
    value: Float[Array, ""]  # the scaled loss + stability penalty at x
    history: Float[Array, " k"]  # objective [rad] at the start and after each iteration
    rejected: Array  # steps refused in all
    streak: Array  # consecutive refused steps
    converged: Array  # the projected step fell below tol


def tune_walking(
    joints: leg.LegJoints,
    task: WalkingTask,
    constraints: Constraints,
    solver: Solver,
    progress: Callable[[Progress], None] | None = None,
) -> TunedGains:
    """`tune.tune` for a `WalkingTask` (see there and `tune._walking`).

    Raises:
        diffsim.InputError: a speed outside Table V, no passive gains with this margin, or a
            checkpoint of another problem.
    """
    wall = time.perf_counter()
    options = solver.walking
    reference = leg.load_reference_gait() if task.reference is None else task.reference
    table = walking_start(task.speed, task.subject)
    margin = constraints.margin
    if margin is None:
        margin = default_margin(min(float(j.total_damping) for j in (joints.knee, joints.ankle)))
    period = task.sample_period
    space = _space(joints, table, period, margin)
    trial = leg.walking_trial(
        reference, speed=task.speed, strides=task.settle + task.strides, sample_period=period
    )
    settle_ticks = int(round(task.settle * trial.period / period))
    kh = tuple(float(k) for k in constraints.stability.human_stiffness)
    bh = float(constraints.human_damping)

    def loss(x):
        return _pooled(walking_errors(space.gains(x), joints, reference, trial, settle_ticks))

    def log_radii(x):
        g = space.gains(x)
        return jnp.log(_radii(g.stiffness, g.damping, joints, period, kh, bh))

    def penalty(x):  # on log |z|max > 0, per state, joint and K_h
        return options.stability_weight * jnp.mean(jnp.maximum(log_radii(x), 0.0))

    # Two compiled walks (one, and a batch of 2 x 20) serve the whole solve; jaxopt runs
    # eagerly around them (jitting its loop around MJX costs minutes of compile).
    single, batch = jax.jit(loss), jax.jit(jax.vmap(loss))
    penalty_and_grad = jax.jit(jax.value_and_grad(penalty))
    violation = jax.jit(lambda x: jnp.max(log_radii(x)))
    # A passive start, and then exactly on jaxopt's feasible set (a no-op up to rounding).
    x0 = space.passive_start(table if task.start is None else task.start)
    x0 = np.asarray(space.project(jnp.asarray(x0)))
    scale = float(single(x0))
    scale = scale if scale > 0 and math.isfinite(scale) else 1.0

    def value(x):
        return single(x) / scale + penalty_and_grad(x)[0]

    cache: dict[bytes, np.ndarray] = {}  # a rejected step asks again at the same x

    def gradient(x):
        key = np.asarray(x).tobytes()
        if key not in cache:
            fd = central_difference_gradient(batch, x, options.step, space.lower, space.upper)
            cache.clear()
            cache[key] = fd / scale + np.asarray(penalty_and_grad(jnp.asarray(x))[1])
        return cache[key]

    project = jax.jit(space.project)
    pg = jaxopt.ProjectedGradient(
        fun=_with_gradient(value, gradient),
        projection=lambda x, _: project(x),
        has_aux=True,
        acceleration=False,
        maxls=options.maxls,
        maxiter=solver.maxiter,
        tol=options.tol,
        jit=False,
    )
    x = jnp.asarray(x0)
    current = value(x)
    carry = Carry(
        x,
        pg.init_state(x, hyperparams_proj=None),
        current,
        jnp.asarray([float(current) * scale]),
        jnp.zeros((), int),
        jnp.zeros((), int),
        jnp.asarray(False),
    )
    key = None
    if solver.checkpoint is not None:
        problem = (x0, scale, space.lower, space.upper, space.a, space.c, joints, trial)
        settings = (settle_ticks, margin, kh, bh, period, options.step, options.maxls)
        key = fingerprint(*problem, (*settings, options.stability_weight, options.tol))

    def say(carry: Carry, note: str | None = None) -> None:
        if progress is not None:
            iteration, objective = len(carry.history) - 1, float(carry.history[-1])
            bad = float(violation(carry.x))
            progress(Progress(iteration, solver.maxiter, objective, bad, note))

    if solver.resume:
        template = carry._replace(history=AnyLength(carry.history.dtype))
        carry = read_checkpoint(solver.checkpoint, template, key)
        say(carry, f"resuming tuning at iteration {_done(carry)} from {solver.checkpoint}")
    resumed_from = _done(carry) if solver.resume else 0
    while _done(carry) < solver.maxiter and _going(carry):
        before = _done(carry)
        carry = _iterate(carry, pg, value, scale)
        reached = _done(carry)
        final = reached >= solver.maxiter or not _going(carry)
        due = final or (reached > before and reached % solver.checkpoint_every == 0)
        note = None
        if key is not None and due and np.all(np.isfinite(np.asarray(carry.x))):
            write_checkpoint(solver.checkpoint, carry, key)
            note = f"checkpoint: iteration {reached} of {solver.maxiter} -> {solver.checkpoint}"
        if reached > before or note:  # an iteration, or the check that found convergence
            say(carry, note)

    return _result(
        joints, task, constraints, solver, carry, space, table, reference, trial, settle_ticks,
        margin, x0, scale, resumed_from, wall,
    )  # fmt: skip


def _done(carry: Carry) -> int:
    return len(carry.history) - 1


def _going(carry: Carry) -> bool:
    return not (
        bool(carry.converged)
        or int(carry.streak) >= MAX_REJECTED
        or float(carry.state.stepsize) < MIN_STEPSIZE
    )


def _iterate(carry: Carry, pg, value, scale: float) -> Carry:
    """One projected-gradient step, taken when it does not raise the loss."""
    x_next, state = pg.update(carry.x, carry.state, hyperparams_proj=None)
    if not float(state.error) > pg.tol:  # the projected gradient step is ~0
        return carry._replace(state=state, converged=jnp.asarray(True))
    # Monotone: jaxopt accepts a step when its line search runs out; on this kinked loss
    # such steps (and its step-size resets) jump uphill, so they are refused and the step
    # halved.
    trial_value = value(x_next)
    if float(trial_value) <= float(carry.value):
        carry = carry._replace(
            x=x_next, state=state, value=trial_value, streak=jnp.zeros_like(carry.streak)
        )
    else:
        state = state._replace(stepsize=0.5 * jnp.minimum(carry.state.stepsize, 1.0))
        carry = carry._replace(state=state, rejected=carry.rejected + 1, streak=carry.streak + 1)
    objective = jnp.asarray([float(carry.value) * scale])
    return carry._replace(history=jnp.concatenate([carry.history, objective]))


def _pooled(errors):
    return jnp.sqrt(jnp.mean(errors * errors))


def _stop(carry: Carry, options) -> str:
    if bool(carry.converged):
        return (
            "converged: the projected step of the central-difference gradient (the loss "
            f"smoothed over +-{options.step:g} of each box) fell below tol"
        )
    if int(carry.streak) >= MAX_REJECTED:
        return f"stalled: {MAX_REJECTED} steps in a row raised the loss and were refused"
    if float(carry.state.stepsize) < MIN_STEPSIZE:
        return f"stalled: the line search's step fell below {MIN_STEPSIZE:g}"
    return "maxiter"


def _result(
    joints, task, constraints, solver, carry, space, table, reference, trial, settle_ticks,
    margin, x0, scale, resumed_from, wall,
) -> TunedGains:  # fmt: skip
    """The tuned, start and table gains checked in a walk compiled apart from the solve's."""
    options, period = solver.walking, task.sample_period
    kh = tuple(float(k) for k in constraints.stability.human_stiffness)
    bh = float(constraints.human_damping)
    best = np.asarray(carry.x)
    tuned, start = space.gains(jnp.asarray(best)), space.gains(jnp.asarray(x0))
    check = jax.jit(
        lambda x: walking_errors(space.gains(x), joints, reference, trial, settle_ticks)
    )
    tuned_performance = performance(check(jnp.asarray(best)))
    table_performance = performance(check(jnp.asarray(space.coordinates(table))))
    tuned_constraints = walking_constraints(tuned, joints, period, margin, kh, bh)
    table_constraints = walking_constraints(table, joints, period, margin, kh, bh)
    iterations, stop = _done(carry), _stop(carry, options)
    error = float(carry.state.error)
    bad = {n: c["margin"] for n, c in tuned_constraints.items() if not c["ok"]}
    binding = min(bad.items(), key=lambda item: item[1]) if bad else None
    warnings = []
    if not bool(carry.converged):
        advice = (
            "raise maxiter, or resume from the checkpoint"
            if stop == "maxiter"
            else "the smoothed slope gives no descent here (a smaller step may)"
        )
        warnings.append(
            f"not converged ({stop}) after {iterations} iterations: gradient-mapping error "
            f"{error:.3g} (tol {options.tol:g}); {advice}"
        )
    if iterations and np.array_equal(best, x0):
        warnings.append("no step lowered the loss: the gains are the passive start")
    if binding is not None:
        unit = tuned_constraints[binding[0]].get("unit", "")
        warnings.append(f"{binding[0]} is violated: margin {binding[1]:.4g} {unit}".rstrip())
    table_passive = all(c["ok"] for n, c in table_constraints.items() if "passivity" in n)
    if tuned_performance["objective"] > table_performance["objective"] and not table_passive:
        warnings.append(
            f"the tuned RMS error {math.degrees(tuned_performance['objective']):.4g} deg is "
            f"above the table gains' {math.degrees(table_performance['objective']):.4g} deg, "
            "whose K_d lies outside the passive set (baseline_constraints): the passive gains "
            "track this walk worse"
        )
    return TunedGains(
        structure="walking_fsm",
        task="walking",
        objective_name=OBJECTIVE,
        sample_period=period,
        kind=joints.knee.kind,
        status="infeasible" if bad else "feasible",
        binding=binding,
        gains=named_gains(tuned),
        baseline=named_gains(table),
        performance=tuned_performance,
        baseline_performance=table_performance,
        constraints=tuned_constraints,
        baseline_constraints=table_constraints,
        robust=None,
        optimiser={
            "method": METHOD,
            "iterations": iterations,
            "rejected_steps": int(carry.rejected),
            "walks_at_most": iterations * (2 * 20 + options.maxls + 2),
            "maxiter": solver.maxiter,
            "step": options.step,
            "history": np.asarray(carry.history).tolist(),
            "margin": margin,
            "strides": task.strides,
            "settle": task.settle,
            "wall_time": time.perf_counter() - wall,
            "scaled_coordinates": best.tolist(),
            "objective": float(carry.value) * scale,
            "converged": bool(carry.converged),
            "gradient_mapping_error": error,
            "stop": stop,
            "tol": options.tol,
            "resumed_from_iteration": resumed_from,
        },
        warnings=tuple(warnings),
        traces={},
        walking=WalkingDetails(
            speed=task.speed,
            gains=tuned,
            start=start,
            table=table,
            start_performance=performance(check(jnp.asarray(x0))),
            adaptation=leg.adaptation(task.speed, task.subject),
        ),
    )
