"""The output-error problem: every trial simulated with one parameter set, against its positions.

The residual of a trial is (simulated - measured position) / noise, one per sample; a
Levenberg-Marquardt solver (`_levenberg_marquardt`) minimises the sum of squares over all trials
at once (one shared `Joint`, per-trial nuisance terms), on normal equations that `_shooting`
assembles from the segments' small Jacobian blocks.

Multiple shooting: an open-loop trial is cut into segments of `segment_ticks` ticks that are
simulated side by side (`vmap`), each from its own initial position and velocity (nuisance
parameters, started at the filtered measurement); continuity residuals ask each segment to end
where the next begins. This keeps a marginally stable plant (a pure integrator, a joint that
sticks and slips) from letting a small early error grow through the whole trial, and the
batched segments make a long trial a short scan (the open-loop segments of all trials of one
sample rate run in one `vmap`). A closed-loop trial is simulated whole, from
its reference, under the controller of its metadata: the loop is stable, and a segment start
would reset the controller's state.

Nuisance per trial: the initial position and velocity of each segment, a position sensor
offset for every gravity trial after the first (the first one's encoder zero is
`gravity_angle`, shared), and optionally an input delay: the recorded torque acts `delay` [s]
later (`delayed_torque`: linear interpolation between samples, so the delay is continuous and
differentiable), within +-`MAX_DELAY_TICKS` samples.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

import diffsim
from diffsim import controllers

from .._data import TrialData
from .._parameters import Parameterisation

_DIVERGED = 1e8  # residual of a sample whose simulation diverged [noise units]
_CONTINUITY = 10.0  # weight of a continuity gap relative to one sample's position error
MAX_DELAY_TICKS = 64  # the torque window kept either side of a segment [samples]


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
    torque_window: Float[Array, "segments window"]  # torque, MAX_DELAY_TICKS either side
    continuity_position: Float[Array, ""]
    continuity_velocity: Float[Array, ""]
    controller: controllers.AbstractController
    gravity: bool = eqx.field(static=True)
    position_offset: bool = eqx.field(static=True)
    delay: bool = eqx.field(static=True, default=False)

    @property
    def segments(self) -> int:
        return self.measured.shape[0]

    @property
    def nuisance_size(self) -> int:
        return 2 * self.segments + int(self.position_offset) + int(self.delay)

    def nuisance(self, z: Float[Array, " nuisance"]) -> dict:
        """Physical nuisance values from the unconstrained ones."""
        s = self.segments
        out = {
            "initial_position": self.start_position + self.position_scale * z[:s],
            "initial_velocity": self.start_velocity + self.velocity_scale * z[s : 2 * s],
        }
        out["position_offset"] = self.position_scale * z[2 * s] if self.position_offset else 0.0
        at = 2 * s + int(self.position_offset)
        # In samples of the unconstrained coordinate: one unit is one sample period.
        out["delay"] = self.inputs.sample_period * z[at] if self.delay else 0.0
        return out


def delayed_torque(window: Float[Array, "segments window"], delay, sample_period: float):
    """Segment torque rows [segments, window - 2 M] that act `delay` [s] (one, or one per
    segment) after they were recorded: u(t - delay), linear between samples, held at the
    window's ends."""
    m = MAX_DELAY_TICKS
    width = window.shape[-1] - 2 * m
    shift = jnp.asarray(delay, window.dtype)[..., None] / sample_period  # one per row, or one
    last = float(window.shape[-1] - 1)
    at = jnp.clip(m + jnp.arange(width, dtype=window.dtype) - shift, 0.0, last)
    floor = jnp.clip(jnp.floor(at), 0.0, last - 1.0)
    frac, left = at - floor, floor.astype(int)
    shape = window.shape[:-1] + (width,)
    lo = jnp.take_along_axis(window, jnp.broadcast_to(left, shape), -1)
    hi = jnp.take_along_axis(window, jnp.broadcast_to(left + 1, shape), -1)
    return lo + frac * (hi - lo)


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
    delay: bool = False,
) -> TrialProblem:
    """Lay a trial out for the fit.

    Args:
        trial: the trial.
        noise: its position noise standard deviation [rad or m].
        states: filtered position and velocity [time] (segment starting values).
        initial: the initial position and velocity at sample 0.
        segment_ticks: ticks per shooting segment; None for one segment (single shooting).
        position_offset: free a sensor offset for this trial.
        delay: free an input delay (an open-loop trial with a recorded torque).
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
    external = zeros if trial.external is None else _pad(trial.external, total)
    if trial.reference is not None and n < total:
        reference[n:] = trial.reference[-1]
    rows = {k: _segment(v, segments, ticks) for k, v in (("w", weight), ("q", measured))}
    rows["w"][:-1, -1] = 0.0  # counted as sample 0 of the next segment
    starts = np.arange(segments) * ticks
    start_position = states[0][starts].copy()
    start_velocity = states[1][starts].copy()
    start_position[0], start_velocity[0] = initial
    reference_rows = _segment(reference, segments, ticks)
    edge = np.pad(torque[:n], (MAX_DELAY_TICKS, total - n + MAX_DELAY_TICKS), mode="edge")
    window = _window(edge, segments, ticks)
    inputs = diffsim.TrialInputs(
        reference=jnp.asarray(reference_rows),
        reference_velocity=jnp.asarray(np.gradient(reference_rows, trial.sample_period, axis=1)),
        torque=jnp.asarray(_segment(torque, segments, ticks)),
        external=jnp.asarray(_segment(external, segments, ticks)),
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
        torque_window=jnp.asarray(window),
        continuity_position=jnp.asarray(_CONTINUITY / noise),
        continuity_velocity=jnp.asarray(_CONTINUITY * min(duration, 0.1) / noise),
        controller=controller,
        gravity=trial.gravity,
        position_offset=position_offset,
        delay=delay,
    )


def _window(edge: np.ndarray, segments: int, ticks: int) -> np.ndarray:
    """Rows [segments, ticks + 1 + 2 M] of a series padded by M = MAX_DELAY_TICKS each side."""
    width = ticks + 1 + 2 * MAX_DELAY_TICKS
    index = np.arange(segments)[:, None] * ticks + np.arange(width)[None, :]
    return edge[index]


def _inputs_with(problem: TrialProblem, nuisance: dict) -> diffsim.TrialInputs:
    inputs = dataclasses.replace(
        problem.inputs,
        initial_position=nuisance["initial_position"],
        initial_velocity=nuisance["initial_velocity"],
    )
    if not problem.delay:
        return inputs
    period = problem.inputs.sample_period
    torque = delayed_torque(problem.torque_window, nuisance["delay"], period)
    return dataclasses.replace(inputs, torque=torque)


def trial_joint(joint: diffsim.Joint, gravity: bool) -> diffsim.Joint:
    """The joint as a trial sees it: without the gravity term where gravity does not act."""
    if gravity or "gravity" not in joint.terms:
        return joint
    return dataclasses.replace(joint, terms=tuple(t for t in joint.terms if t != "gravity"))


def simulate_problem(joint: diffsim.Joint, z, problem: TrialProblem, substeps: int, unroll=1):
    """The segments' trajectories [segments, ticks + 1] and the nuisance values (`unroll`:
    `diffsim.simulate`'s, the same trajectories in a loop of another shape)."""
    joint = trial_joint(joint, problem.gravity)
    nuisance = problem.nuisance(z)

    def one(inputs):
        return diffsim.simulate(joint, problem.controller, inputs, substeps=substeps, unroll=unroll)

    return jax.vmap(one)(_inputs_with(problem, nuisance)), nuisance


def combine(problem: TrialProblem, position, end_velocity, nuisance):
    """Residuals [segments, ticks + 1] of the samples and the two continuity gaps [segments - 1]
    of a trial from its segments' positions and end velocities."""
    predicted = position + nuisance["position_offset"]
    errors = (predicted - problem.measured) * problem.weight
    gap_q = (position[:-1, -1] - nuisance["initial_position"][1:]) * problem.continuity_position
    gap_v = (end_velocity[:-1] - nuisance["initial_velocity"][1:]) * problem.continuity_velocity
    return finite(errors, _DIVERGED), finite(gap_q, _DIVERGED), finite(gap_v, _DIVERGED)


def trial_residuals(
    joint, z, problem: TrialProblem, substeps: int, unroll: int = 1
) -> Float[Array, " residuals"]:
    """Weighted position errors of every sample, then the continuity gaps."""
    trajectory, nuisance = simulate_problem(joint, z, problem, substeps, unroll)
    errors, gap_q, gap_v = combine(
        problem, trajectory.position, trajectory.velocity[:, -1], nuisance
    )
    return jnp.concatenate([errors.ravel(), gap_q, gap_v])


def finite(r, fill: float):
    """A step into parameters where the simulation diverges gets a huge, finite residual (so
    the step is rejected) instead of a NaN that would end the solve."""
    return jnp.where(jnp.isfinite(r), r, fill)


@dataclasses.dataclass(frozen=True)
class Layout:
    """Static facts of a fit: the joint's structure and where each trial's nuisance sits.

    `gravity`: whether the joint has a gravity term at all (some trial has gravity); without
    one the fit's joint skips its sine in every substep. `fixed_terms`: the other
    position-dependent terms (cogging, stops) that the user's fixed values switch on.
    """

    friction: str
    joint: str
    substeps: int
    sizes: tuple[int, ...]
    gravity: bool = True
    fixed_terms: tuple[str, ...] = ()

    @property
    def terms(self) -> tuple[str, ...]:
        gravity = ("gravity",) if self.gravity and self.joint == "rotary" else ()
        return gravity + tuple(t for t in self.fixed_terms if t != "gravity")


def joint_of(values: dict, layout: Layout) -> diffsim.Joint:
    """The fit's joint: only the position-dependent terms it needs (gravity where a trial has
    it; cogging and stops only where the user fixed their values)."""
    joint = diffsim.Joint(friction=layout.friction, kind=layout.joint, terms=layout.terms)
    return diffsim.replace(joint, **values)


def split(x, param: Parameterisation, layout: Layout):
    """The unconstrained vector into (physical part, per-trial nuisance parts)."""
    k = len(param.free)
    parts, start = [], k
    for size in layout.sizes:
        parts.append(x[start : start + size])
        start += size
    return x[:k], parts


def residuals(x, param: Parameterisation, problems, layout: Layout):
    """Every trial's residuals, concatenated: the plain reference of `_shooting`'s blocks."""
    shared, parts = split(x, param, layout)
    joint = joint_of(param.physical(shared), layout)
    return jnp.concatenate(
        [
            trial_residuals(joint, z, p, layout.substeps)
            for z, p in zip(parts, problems, strict=True)
        ]
    )
