"""Output error: simulate every trial with one parameter set and compare positions.

The residual of a trial is (simulated - measured position) / noise, one per sample; the
Levenberg-Marquardt solver of optimistix minimises the sum of squares over all trials at once
(one shared `Joint`, per-trial nuisance terms).

Multiple shooting: an open-loop trial is cut into segments of `segment_ticks` ticks that are
simulated side by side (`vmap`), each from its own initial position and velocity (nuisance
parameters, started at the filtered measurement); continuity residuals ask each segment to end
where the next begins. This keeps a marginally stable plant (a pure integrator, a joint that
sticks and slips) from letting a small early error grow through the whole trial, and the
batched segments make a long trial a short scan. A closed-loop trial is simulated whole, from
its reference, under the controller of its metadata: the loop is stable, and a segment start
would reset the controller's state.

Nuisance per trial: the initial position and velocity of each segment, and a position sensor
offset for every gravity trial after the first (the first one's encoder zero is
`gravity_angle`, shared).
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

import diffsim
from diffsim import controllers

from ._data import TrialData
from ._parameters import Parameterisation

_DIVERGED = 1e8  # residual of a sample whose simulation diverged [noise units]
_CONTINUITY = 10.0
_FIRST_STEP = 10.0  # weight of a continuity gap relative to one sample's position error


class TrialProblem(eqx.Module):
    """One trial laid out for the residual function (arrays [segments, ticks + 1]).

    Sample j of segment k is tick k L + j; the last sample of a segment is the first of the
    next (it carries the continuity residual), so each measured sample is weighted once.
    """

    inputs: diffsim.TrialInputs
    measured: Float[Array, "segments ticks"]
    weight: Float[Array, "segments ticks"]
    start_position: Float[Array, " segments"]
    start_velocity: Float[Array, " segments"]
    position_scale: Float[Array, ""]
    velocity_scale: Float[Array, ""]
    noise: Float[Array, ""]
    continuity_position: Float[Array, ""]
    continuity_velocity: Float[Array, ""]
    controller: controllers.AbstractController
    gravity: bool = eqx.field(static=True)
    position_offset: bool = eqx.field(static=True)

    @property
    def segments(self) -> int:
        return self.measured.shape[0]

    @property
    def nuisance_size(self) -> int:
        return 2 * self.segments + int(self.position_offset)

    def nuisance(self, z: Float[Array, " nuisance"]) -> dict:
        """Physical nuisance values from the unconstrained ones."""
        s = self.segments
        out = {
            "initial_position": self.start_position + self.position_scale * z[:s],
            "initial_velocity": self.start_velocity + self.velocity_scale * z[s : 2 * s],
        }
        out["position_offset"] = self.position_scale * z[2 * s] if self.position_offset else 0.0
        return out


def _pad(x: np.ndarray, length: int) -> np.ndarray:
    return np.concatenate([x, np.zeros(length - len(x))]) if length > len(x) else x[:length]


def _segment(x: np.ndarray, segments: int, ticks: int) -> np.ndarray:
    """[S L + 1] samples into overlapping rows [S, L + 1]."""
    index = np.arange(segments)[:, None] * ticks + np.arange(ticks + 1)[None, :]
    return x[index]


def trial_problem(
    trial: TrialData,
    *,
    noise: float,
    states: tuple[np.ndarray, np.ndarray],
    initial: tuple[float, float],
    segment_ticks: int | None,
    position_offset: bool = False,
) -> TrialProblem:
    """Lay a trial out for the fit.

    Args:
        trial: the trial.
        noise: its position noise standard deviation [rad or m].
        states: filtered position and velocity [time] (segment starting values).
        initial: the initial position and velocity at sample 0.
        segment_ticks: ticks per shooting segment; None for one segment (single shooting).
        position_offset: free a sensor offset for this trial.
    """
    n = len(trial)
    ticks = n - 1 if segment_ticks is None or trial.closed_loop else min(segment_ticks, n - 1)
    segments = max(1, math.ceil((n - 1) / ticks))
    total = segments * ticks + 1
    weight = np.zeros(total)
    weight[:n] = 1.0 / noise
    measured = _pad(trial.position, total)
    zeros = np.zeros(total)
    torque = zeros if trial.torque is None else _pad(trial.torque, total)
    reference = zeros if trial.reference is None else _pad(trial.reference, total)
    if trial.reference is not None and n < total:
        reference[n:] = trial.reference[-1]
    rows = {k: _segment(v, segments, ticks) for k, v in (("w", weight), ("q", measured))}
    rows["w"][:-1, -1] = 0.0  # counted as sample 0 of the next segment
    starts = np.arange(segments) * ticks
    start_position = states[0][starts].copy()
    start_velocity = states[1][starts].copy()
    start_position[0], start_velocity[0] = initial
    reference_rows = _segment(reference, segments, ticks)
    inputs = diffsim.TrialInputs(
        reference=jnp.asarray(reference_rows),
        reference_velocity=jnp.asarray(np.gradient(reference_rows, trial.sample_period, axis=1)),
        torque=jnp.asarray(_segment(torque, segments, ticks)),
        external=jnp.zeros((segments, ticks + 1)),
        initial_position=jnp.asarray(start_position),
        initial_velocity=jnp.asarray(start_velocity),
        sample_period=trial.sample_period,
    )
    if trial.closed_loop:
        controller = diffsim.controller_from_spec(trial.controller)
    else:
        controller = controllers.Playback()
    span = float(np.ptp(trial.position)) or 1.0
    position_scale = max(10 * noise, 1e-3 * span)
    duration = ticks * trial.sample_period
    return TrialProblem(
        inputs=inputs,
        measured=jnp.asarray(rows["q"]),
        weight=jnp.asarray(rows["w"]),
        start_position=jnp.asarray(start_position),
        start_velocity=jnp.asarray(start_velocity),
        position_scale=jnp.asarray(position_scale),
        velocity_scale=jnp.asarray(position_scale / min(duration, 0.1)),
        noise=jnp.asarray(noise),
        continuity_position=jnp.asarray(_CONTINUITY / noise),
        continuity_velocity=jnp.asarray(_CONTINUITY * min(duration, 0.1) / noise),
        controller=controller,
        gravity=trial.gravity,
        position_offset=position_offset,
    )


def _inputs_with(problem: TrialProblem, nuisance: dict) -> diffsim.TrialInputs:
    return dataclasses.replace(
        problem.inputs,
        initial_position=nuisance["initial_position"],
        initial_velocity=nuisance["initial_velocity"],
    )


def _trial_joint(joint: diffsim.Joint, problem: TrialProblem) -> diffsim.Joint:
    if problem.gravity:
        return joint
    return diffsim.replace(joint, gravity=jnp.zeros_like(joint.gravity))


def simulate_problem(joint: diffsim.Joint, z, problem: TrialProblem, substeps: int):
    """The segments' trajectories [segments, ticks + 1] and the nuisance values."""
    joint = _trial_joint(joint, problem)
    nuisance = problem.nuisance(z)

    def one(inputs):
        return diffsim.simulate(joint, problem.controller, inputs, substeps=substeps)

    return jax.vmap(one)(_inputs_with(problem, nuisance)), nuisance


def _value_and_jacfwd(f, a):
    """f(a) and its Jacobian (last axis: d/da) by forward mode; f(a) is evaluated once."""
    basis = jnp.eye(a.shape[0], dtype=a.dtype)
    return jax.vmap(lambda t: jax.jvp(f, (a,), (t,)), out_axes=(None, -1))(basis)


def _trial_linearised(shared, z, param, problem: TrialProblem, layout):
    """Residuals of a trial and their Jacobian, exploiting that segment k depends only on the
    shared parameters and its own initial state: forward mode with p + 2 tangents per
    segment, not p + 2 S (multiple shooting's block structure)."""
    nuisance = problem.nuisance(z)
    inputs = _inputs_with(problem, nuisance)

    def segment(a, inputs):
        joint = _trial_joint(joint_of(param.physical(a[:-2]), layout), problem)
        inputs = dataclasses.replace(inputs, initial_position=a[-2], initial_velocity=a[-1])
        trajectory = diffsim.simulate(joint, problem.controller, inputs, substeps=layout.substeps)
        return trajectory.position, trajectory.velocity[-1]

    def one(q0, v0, inputs):
        a = jnp.concatenate([shared, q0[None], v0[None]])
        return _value_and_jacfwd(lambda a: segment(a, inputs), a)

    (position, end_velocity), (d_position, d_end_velocity) = jax.vmap(one)(
        nuisance["initial_position"], nuisance["initial_velocity"], inputs
    )
    return position, end_velocity, d_position, d_end_velocity, nuisance


def _combine(problem: TrialProblem, position, end_velocity, nuisance):
    predicted = position + nuisance["position_offset"]
    errors = ((predicted - problem.measured) * problem.weight).ravel()
    gap_q = (position[:-1, -1] - nuisance["initial_position"][1:]) * problem.continuity_position
    gap_v = (end_velocity[:-1] - nuisance["initial_velocity"][1:]) * problem.continuity_velocity
    return _finite(jnp.concatenate([errors, gap_q, gap_v]), _DIVERGED)


def trial_residuals(joint, z, problem: TrialProblem, substeps: int) -> Float[Array, " residuals"]:
    """Weighted position errors of every sample, then the continuity gaps."""
    trajectory, nuisance = simulate_problem(joint, z, problem, substeps)
    return _combine(problem, trajectory.position, trajectory.velocity[:, -1], nuisance)


def _trial_tangent(problem, t_shared, t_z, d_position, d_end_velocity):
    """The residuals' directional derivative along (t_shared, t_z)."""
    s = problem.segments
    t_q0 = problem.position_scale * t_z[:s]
    t_v0 = problem.velocity_scale * t_z[s : 2 * s]
    t_offset = problem.position_scale * t_z[2 * s] if problem.position_offset else 0.0
    direction = jnp.concatenate(
        [jnp.broadcast_to(t_shared, (s, t_shared.shape[0])), t_q0[:, None], t_v0[:, None]], 1
    )
    dq = jnp.einsum("kjp,kp->kj", d_position, direction)
    dv_end = jnp.einsum("kp,kp->k", d_end_velocity, direction)
    errors = ((dq + t_offset) * problem.weight).ravel()
    gap_q = (dq[:-1, -1] - t_q0[1:]) * problem.continuity_position
    gap_v = (dv_end[:-1] - t_v0[1:]) * problem.continuity_velocity
    return _finite(jnp.concatenate([errors, gap_q, gap_v]), 0.0)


def _finite(r, fill: float):
    """A step into parameters where the simulation diverges gets a huge, finite residual (so
    the trust region rejects it) instead of a NaN that would end the solve."""
    return jnp.where(jnp.isfinite(r), r, fill)


@dataclasses.dataclass(frozen=True)
class Layout:
    """Static facts of a fit: the joint's structure and where each trial's nuisance sits."""

    friction: str
    joint: str
    substeps: int
    sizes: tuple[int, ...]


def joint_of(values: dict, layout: Layout) -> diffsim.Joint:
    return diffsim.replace(diffsim.Joint(friction=layout.friction, kind=layout.joint), **values)


def split(x, param: Parameterisation, layout: Layout):
    """The unconstrained vector into (physical part, per-trial nuisance parts)."""
    k = len(param.free)
    parts, start = [], k
    for size in layout.sizes:
        parts.append(x[start : start + size])
        start += size
    return x[:k], parts


@eqx.filter_custom_jvp
def residuals(x, param: Parameterisation, problems, layout: Layout):
    """Every trial's residuals, concatenated (differentiated by `_residuals_jvp`)."""
    shared, parts = split(x, param, layout)
    joint = joint_of(param.physical(shared), layout)
    return jnp.concatenate(
        [
            trial_residuals(joint, z, p, layout.substeps)
            for z, p in zip(parts, problems, strict=True)
        ]
    )


@residuals.def_jvp
def _residuals_jvp(primals, tangents):
    x, param, problems, layout = primals
    tx = tangents[0]
    shared, parts = split(x, param, layout)
    t_shared, t_parts = split(tx if tx is not None else jnp.zeros_like(x), param, layout)
    values, derivatives = [], []
    for z, t_z, problem in zip(parts, t_parts, problems, strict=True):
        position, end_velocity, d_position, d_end_velocity, nuisance = _trial_linearised(
            shared, z, param, problem, layout
        )
        values.append(_combine(problem, position, end_velocity, nuisance))
        derivatives.append(_trial_tangent(problem, t_shared, t_z, d_position, d_end_velocity))
    return jnp.concatenate(values), jnp.concatenate(derivatives)


@eqx.filter_jit
def _solve(x0, param, problems, layout: Layout, rtol: float, atol: float, max_steps: int):
    args = (param, problems, layout)
    # Levenberg-Marquardt damps every coordinate alike, but the columns of J differ by many
    # orders of magnitude (a mass in kg, an initial velocity); solve in u = d (x - x0), d the
    # column norms of J at the start (Marquardt's scaling, frozen), so each column has norm 1.
    d = jnp.linalg.norm(jax.jacfwd(residuals)(x0, *args), axis=0)
    # An inert column must not get a huge step; and the first trust region (|u| ~ 1) is
    # shrunk by _FIRST_STEP so that a poor start does not leap into a far basin.
    d = jnp.maximum(d, 1e-6 * jnp.max(d)) * _FIRST_STEP

    def fn(u, args):
        return residuals(x0 + u / d, *args)

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    u0 = jnp.zeros_like(x0)
    solution = optx.least_squares(fn, solver, u0, args, max_steps=max_steps, throw=False)
    x = x0 + solution.value / d
    r, jacobian = residuals(x, *args), jax.jacfwd(residuals)(x, *args)
    return x, solution.result, solution.stats["num_steps"], r, jacobian


@dataclasses.dataclass(frozen=True)
class OutputErrorFit:
    """The optimum, its residuals and Jacobian (in the unconstrained coordinates)."""

    x: np.ndarray
    residuals: np.ndarray
    jacobian: np.ndarray
    success: bool
    message: str
    steps: int


def fit_output_error(
    x0,
    param: Parameterisation,
    problems: tuple[TrialProblem, ...],
    layout: Layout,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    max_steps: int = 100,
) -> OutputErrorFit:
    """Levenberg-Marquardt from `x0` (physical then nuisance, unconstrained)."""
    x, result, steps, r, jac = _solve(
        jnp.asarray(x0), param, tuple(problems), layout, rtol, atol, max_steps
    )
    success = bool(result == optx.RESULTS.successful)
    message = "converged" if success else _message(result)
    return OutputErrorFit(
        np.asarray(x), np.asarray(r), np.asarray(jac), success, message, int(steps)
    )


def _message(result) -> str:
    for name in ("max_steps_reached", "nonlinear_divergence", "nonlinear_max_steps_reached"):
        member = getattr(optx.RESULTS, name, None)
        if member is not None and bool(result == member):
            return name.replace("_", " ")
    return "did not converge"
