"""Levenberg-Marquardt on the normal equations, as an optimistix least-squares solver.

The output-error residuals have a block structure (each shooting segment depends on the shared
parameters and its own start), so their Gauss-Newton matrix H = J^T J and gradient g = J^T r
are assembled from small blocks far more cheaply than from a dense J (`_output_error`). This
solver therefore takes `linearise(x) -> (cost, g, H, aux)`, cost = r^T r / 2, and never sees J.

It runs as `optimistix.least_squares` with a solver of its own (`BlockLevenbergMarquardt`):
optimistix's `LevenbergMarquardt` reaches J^T J through a linear operator of the residual
function, that is one Jacobian-vector product through every simulated trial per parameter
(86 on a chirp plus a free swing), where the blocks need the tangents of each segment's own 8;
the residual function `fn` is what optimistix solves for (and what its implicit adjoint would
differentiate), the linearisation is the solver's.

Each iteration solves (H + lambda D^2) dx = -g, with D^2 the running maximum of diag(H)
(Moré's scaling: invariant to the units of x), evaluates the trial point, and accepts it when
the actual decrease is a fair fraction of the one the quadratic model predicted; lambda follows
Nielsen's rule (Madsen, Nielsen and Tingleff, "Methods for non-linear least squares problems",
2004, section 3.2). The trial point's linearisation is kept when accepted, so an accepted step
costs one `linearise`, and so does a rejected one.

A step may also be bounded coordinate-wise (`max_move`, a box trust region): a step that would
move some x_i by more than max_move_i is shortened along its own direction. On stick-slip fits
from far starts the Gauss-Newton step leaps along the washboard coordinate (`stribeck_velocity`
shrank 40-fold in three accepted steps while the other parameters were still off) and the fit
then creeps back through the rungs, or stays in a far one: on the benchmark's Stribeck chirp
plus swing from 2x off (`benchmarks/identify_speed.py`, seeds 0-3), unbounded steps took
42-72 iterations and on seed 3 ended at static +227 %; bounded to 0.25 per physical
coordinate, 34-66, all at the same optimum as from the equation-error start.

It stops when an accepted step moved every coordinate by less than `xtol` of its conditional
standard deviation sqrt(2 cost / m / H_ii) (m residuals): with residuals in noise units that
is a statistical tolerance, not a units-dependent one; or when the step's relative decrease
of the cost is below `ftol`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int, PyTree

_ACCEPT = 1e-4  # least ratio of actual to predicted decrease for a step to be taken
_LAMBDA0 = 1e-3  # first damping, relative to the scaling D^2


class LMResult(eqx.Module):
    """Where the solver stopped: x, cost r^T r / 2, g, H and the kept `aux` there; `result`
    is optimistix's code: successful, max steps reached, or divergence (the damping grew
    past 1e16: no step lowers the cost)."""

    x: Float[Array, " n"]
    cost: Float[Array, ""]
    gradient: Float[Array, " n"]
    hessian: Float[Array, "n n"]
    aux: PyTree
    steps: Int[Array, ""]
    accepted: Int[Array, ""]
    converged: Bool[Array, ""]
    result: optx.RESULTS


class _State(eqx.Module):
    cost: Float[Array, ""]
    g: Float[Array, " n"]
    h: Float[Array, "n n"]
    aux: PyTree
    scale: Float[Array, " n"]
    damping: Float[Array, ""]
    nu: Float[Array, ""]
    steps: Int[Array, ""]
    accepted: Int[Array, ""]
    converged: Bool[Array, ""]


class BlockLevenbergMarquardt(optx.AbstractLeastSquaresSolver):
    """Levenberg-Marquardt whose Gauss-Newton pieces come from `linearise(y) -> (cost, g, H,
    aux)` rather than from the residual function's Jacobian.

    `atol` is the step tolerance in conditional standard deviations, `rtol` the least relative
    decrease of the cost; both, `max_steps` and the step bound `max_move` [n] may be traced,
    so fits that differ only in them share one compiled loop (optimistix's own `max_steps`
    is static, so it is left unbounded and this solver stops itself).
    """

    linearise: Callable
    residuals: Any  # how many residuals r has (for the conditional standard deviations)
    max_steps: Any
    rtol: Any
    atol: Any
    max_move: Any = None
    progress: Callable | None = None
    norm: Callable = optx.max_norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags) -> _State:
        n = y.shape[0]
        aux = jax.tree.map(jnp.zeros_like, jax.eval_shape(self.linearise, y)[3])
        zero = jnp.zeros((), y.dtype)
        return _State(
            jnp.asarray(jnp.inf, y.dtype), jnp.zeros(n), jnp.eye(n), aux, jnp.ones(n),
            zero + _LAMBDA0, zero + 2.0, jnp.asarray(0), jnp.asarray(0), jnp.asarray(False),
        )  # fmt: skip

    def step(self, fn, y, args, options, s: _State, tags):
        # The first iteration evaluates y0, so `linearise` is compiled once, inside the loop.
        first = s.steps == 0
        dx = jnp.where(first, 0.0, -jnp.linalg.solve(s.h + s.damping * jnp.diag(s.scale), s.g))
        if self.max_move is not None:
            bound = jnp.min(self.max_move / jnp.maximum(jnp.abs(dx), 1e-300))
            dx = dx * jnp.minimum(1.0, bound)
        predicted = -(s.g @ dx + 0.5 * dx @ (s.h @ dx))
        cost, g, h, aux = self.linearise(y + dx)
        actual = s.cost - cost
        rho = actual / jnp.maximum(predicted, 1e-300)
        take = first | (jnp.isfinite(cost) & (rho > _ACCEPT) & (predicted > 0))
        sigma2 = 2 * s.cost / self.residuals
        small = jnp.all(
            jnp.abs(dx) * jnp.sqrt(jnp.maximum(s.h.diagonal(), 0.0) / sigma2) < self.atol
        )
        flat = actual <= self.rtol * s.cost
        damping = jnp.where(
            first,
            s.damping,
            jnp.where(
                take, s.damping * jnp.maximum(1 / 3, 1 - (2 * rho - 1) ** 3), s.damping * s.nu
            ),
        )
        if self.progress is not None:
            jax.debug.callback(self.progress, s.steps, jnp.where(take, cost, s.cost), damping)
        pick = lambda new, old: jax.tree.map(lambda a, b: jnp.where(take, a, b), new, old)
        # Moré's scaling: the largest diag(H) seen, floored so an inert column gets no leap.
        top = jnp.maximum(s.scale, jnp.diag(h))
        top = jnp.maximum(top, 1e-12 * jnp.max(top))
        state = _State(
            pick(cost, s.cost),
            pick(g, s.g),
            pick(h, s.h),
            pick(aux, s.aux),
            jnp.where(
                first,
                jnp.maximum(jnp.diag(h), 1e-12 * jnp.max(jnp.diag(h))),
                jnp.where(take, top, s.scale),
            ),
            damping,
            jnp.where(take, 2.0, 2 * s.nu),
            s.steps + 1,
            s.accepted + jnp.where(take & ~first, 1, 0),
            ~first
            & ((take & (small | flat)) | (~take & small & (predicted <= self.rtol * s.cost))),
        )
        return pick(y + dx, y), state, None

    def terminate(self, fn, y, args, options, s: _State, tags):
        out_of_steps = s.steps > self.max_steps
        stuck = s.damping >= 1e16  # no step lowers the cost
        stop = s.converged | out_of_steps | stuck
        # optimistix stops on the first result that is not successful: only a stop may set one.
        result = optx.RESULTS.where(
            stuck & ~s.converged,
            optx.RESULTS.nonlinear_divergence,
            optx.RESULTS.where(
                out_of_steps & ~s.converged,
                optx.RESULTS.nonlinear_max_steps_reached,
                optx.RESULTS.successful,
            ),
        )
        return stop, result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


def levenberg_marquardt(
    linearise: Callable,
    x0: Float[Array, " n"],
    *,
    residuals: int,
    max_steps: int,
    xtol: float,
    ftol: float,
    progress: Callable | None = None,
    max_move: Float[Array, " n"] | None = None,
    residual_function: Callable | None = None,
) -> LMResult:
    """Minimise r(x)^T r(x) / 2 from `x0`, given `linearise(x) -> (cost, g, H, aux)`.

    Args:
        linearise: the cost, J^T r, J^T J and anything to keep (`aux`) at x; a non-finite
            cost marks a point where the model diverged (the step is rejected).
        x0: the start [n].
        residuals: how many residuals r has (for the conditional standard deviations).
        max_steps: most iterations (accepted or not); may be traced, as may the tolerances,
            so fits that differ only in them share one compiled loop.
        xtol: stop when every |dx_i| < xtol sqrt(2 cost / residuals / H_ii).
        ftol: or when an accepted step lowered the cost by less than ftol of it.
        progress: `progress(step, cost, damping)` called from the loop (a host callback).
        max_move: most |dx_i| of one step [n] (inf: unbounded); None: no bound.
        residual_function: r(x) itself, what optimistix is told it solves for (only traced
            for its shape: the loop runs on `linearise`); by default a stand-in of r's
            length-1 norm, sqrt(2 cost).

    Call it inside `jit`: it is one `lax.while_loop`.
    """
    if residual_function is None:
        residual_function = lambda x: jnp.sqrt(2 * linearise(x)[0])[None]  # noqa: E731
    solver = BlockLevenbergMarquardt(
        linearise, residuals, max_steps, ftol, xtol, max_move=max_move, progress=progress
    )
    solution = optx.least_squares(
        lambda x, _: residual_function(x), solver, x0, max_steps=None, throw=False
    )
    s = solution.state
    return LMResult(
        solution.value, s.cost, s.g, s.h, s.aux, s.steps - 1, s.accepted, s.converged,
        solution.result,
    )  # fmt: skip
