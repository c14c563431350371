"""Multiple shooting's normal equations, assembled from each segment's small Jacobian block.

Segment k of a trial depends only on the p shared parameters, its own start (q0_k, v0_k) and
the trial's input delay (where fitted), so forward mode needs p + 2 (+ 1) tangents per segment
(not p + 2 S), and its residual rows touch p + 6 columns of x: the shared ones, its start, the
trial's sensor offset, the next segment's start (through the continuity gaps) and the trial's
delay. Each segment's rows therefore form a local block A_k [rows, p + 6] with a static map to
the columns of x, and

    H = J^T J = sum_k P_k^T (A_k^T A_k) P_k,    g = J^T r = sum_k P_k^T (A_k^T r_k)

cost N (p + 6)^2 flops instead of the N n^2 of a dense J (n = p + 2 S + offsets).

The open-loop segments of all trials of one sample rate and segment length are simulated in
one `vmap` (a gravity flag per segment switches the gravity torque off where it does not act),
so a fit compiles one scan body per rate, not one per trial, and runs one scan, not one per
trial; each closed-loop trial is simulated whole on its own.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

import diffsim
from diffsim import controllers

from .._parameters import Parameterisation
from ._problem import (
    Layout,
    TrialProblem,
    combine,
    delayed_torque,
    finite,
    joint_of,
    split,
    trial_joint,
)


class Group(eqx.Module):
    """Segments of one or more trials simulated side by side (arrays [segments, ...]).

    `members` holds (trial index, first segment in the group, segments) for each trial.
    """

    inputs: diffsim.TrialInputs
    gravity: Float[Array, " segments"]
    torque_window: Float[Array, "segments window"]
    controller: controllers.AbstractController
    members: tuple[tuple[int, int, int], ...] = eqx.field(static=True)
    has_gravity: bool = eqx.field(static=True)
    has_delay: bool = eqx.field(static=True)


def groups(problems: tuple[TrialProblem, ...]) -> tuple[Group, ...]:
    """Batch the open-loop trials by (sample period, segment length); closed loops alone.

    Sample periods equal to nine digits count as one (they are medians of logged time
    stamps); the group runs at its first trial's.
    """
    keys: dict = {}
    for i, p in enumerate(problems):
        open_loop = isinstance(p.controller, controllers.Playback)
        shape = (float(f"{p.inputs.sample_period:.9g}"), p.measured.shape[1])
        keys.setdefault(shape if open_loop else ("closed", i), []).append(i)
    return tuple(_group([problems[i] for i in members], members) for members in keys.values())


def _group(members: list[TrialProblem], indices: list[int]) -> Group:
    stack = lambda field: jnp.concatenate([getattr(p.inputs, field) for p in members])
    inputs = diffsim.TrialInputs(
        *(stack(f) for f in ("reference", "reference_velocity", "torque", "external")),
        *(stack(f) for f in ("initial_position", "initial_velocity")),
        sample_period=members[0].inputs.sample_period,
    )
    firsts = np.cumsum([0] + [p.segments for p in members])[:-1]
    gravity = np.concatenate([np.full(p.segments, float(p.gravity)) for p in members])
    return Group(
        inputs,
        jnp.asarray(gravity),
        jnp.concatenate([p.torque_window for p in members]),
        members[0].controller,
        tuple((i, int(f), p.segments) for i, f, p in zip(indices, firsts, members, strict=True)),
        bool(gravity.any()),
        any(p.delay for p in members),
    )


class TrialBlocks(eqx.Module):
    """A trial's residual rows and their Jacobian blocks, per segment.

    Rows of segment k: its ticks + 1 samples, then its two continuity gaps (zero for the last
    segment). `columns` [segments, p + 6] maps each block column to x (n: none).
    """

    position: Float[Array, "segments samples"]
    residuals: Float[Array, "segments rows"]
    blocks: Float[Array, "segments rows local"]
    columns: Int[Array, "segments local"]


def _value_and_jacfwd(f, a):
    """f(a) and its Jacobian (last axis: d/da) by forward mode; f(a) is evaluated once."""
    basis = jnp.eye(a.shape[0], dtype=a.dtype)
    return jax.vmap(lambda t: jax.jvp(f, (a,), (t,)), out_axes=(None, -1))(basis)


def _segment_joint(joint: diffsim.Joint, group: Group, gravity) -> diffsim.Joint:
    """A segment's joint: gravity scaled by its flag (0 or 1), or no gravity term at all."""
    joint = trial_joint(joint, group.has_gravity)
    if "gravity" not in joint.terms:
        return joint
    return diffsim.replace(joint, gravity=joint.gravity * gravity)


def _simulate_group(shared, starts, group: Group, param: Parameterisation, layout: Layout):
    """Positions [S, L + 1], end velocities [S] and their derivatives in (shared, q0, v0) and,
    where the group fits delays, the segment's delay [s] (last)."""
    period = group.inputs.sample_period

    def segment(a, inputs, gravity, window):
        k = a.shape[0] - 2 - int(group.has_delay)
        joint = _segment_joint(joint_of(param.physical(a[:k]), layout), group, gravity)
        inputs = dataclasses.replace(inputs, initial_position=a[k], initial_velocity=a[k + 1])
        if group.has_delay:
            torque = delayed_torque(window[None], a[k + 2], period)[0]
            inputs = dataclasses.replace(inputs, torque=torque)
        trajectory = diffsim.simulate(joint, group.controller, inputs, substeps=layout.substeps)
        return trajectory.position, trajectory.velocity[-1]

    def one(q0, v0, d, inputs, gravity, window):
        tail = [d[None]] if group.has_delay else []
        a = jnp.concatenate([shared, q0[None], v0[None], *tail])
        return _value_and_jacfwd(lambda a: segment(a, inputs, gravity, window), a)

    return jax.vmap(one)(*starts, group.inputs, group.gravity, group.torque_window)


def _segment_delays(nuisances: list[dict], group: Group) -> Float[Array, " segments"]:
    """Each segment's delay [s] from its trial's nuisance values (0 where none is fitted)."""
    return jnp.concatenate(
        [
            jnp.broadcast_to(jnp.asarray(n["delay"], group.torque_window.dtype), (count,))
            for n, (_, _, count) in zip(nuisances, group.members, strict=True)
        ]
    )


def positions(
    x, param: Parameterisation, problems, groups_: tuple[Group, ...], layout: Layout,
    ends: bool = False,
):  # fmt: skip
    """Every trial's simulated segments [segments, ticks + 1] at x (no derivatives); with
    `ends`, (segments, end velocities [segments]) per trial."""
    shared, parts = split(x, param, layout)
    joint = joint_of(param.physical(shared), layout)
    out: list = [None] * len(problems)
    for group in groups_:
        starts = [problems[i].nuisance(parts[i]) for i, _, _ in group.members]
        inputs = dataclasses.replace(
            group.inputs,
            initial_position=jnp.concatenate([s["initial_position"] for s in starts]),
            initial_velocity=jnp.concatenate([s["initial_velocity"] for s in starts]),
        )
        if group.has_delay:
            delays = _segment_delays(starts, group)
            torque = delayed_torque(group.torque_window, delays, group.inputs.sample_period)
            inputs = dataclasses.replace(inputs, torque=torque)

        position, end = jax.vmap(
            lambda inputs, gravity, group=group: _position_and_end(diffsim.simulate(
                _segment_joint(joint, group, gravity), group.controller, inputs,
                substeps=layout.substeps,
            ))
        )(inputs, group.gravity)  # fmt: skip
        for i, first, count in group.members:
            rows = slice(first, first + count)
            out[i] = (position[rows], end[rows]) if ends else position[rows]
    return tuple(out)


def _position_and_end(trajectory):
    return trajectory.position, trajectory.velocity[-1]


def _columns(p: int, base: int, problem: TrialProblem, n: int) -> np.ndarray:
    s = problem.segments
    k = np.arange(s)
    none = np.full(s, n)
    offset = np.full(s, base + 2 * s) if problem.position_offset else none
    delay = np.full(s, base + 2 * s + int(problem.position_offset)) if problem.delay else none
    following = np.where(k < s - 1, base + k + 1, n)
    return np.stack(
        [*(np.full(s, j) for j in range(p)), base + k, base + s + k, offset,
         following, np.where(k < s - 1, base + s + k + 1, n), delay],
        axis=1,
    )  # fmt: skip


def _trial_blocks(
    problem: TrialProblem, z, position, end_velocity, d_position, d_end, columns, delayed: bool
):
    p = d_position.shape[-1] - 2 - int(delayed)
    nuisance = problem.nuisance(z)
    errors, gap_q, gap_v = combine(problem, position, end_velocity, nuisance)
    ps, vs = problem.position_scale, problem.velocity_scale
    chain = jnp.concatenate([jnp.ones(p), jnp.stack([ps, vs])])  # d(q0, v0) / dz
    zeros = jnp.zeros(d_position.shape[:-1] + (1,))
    offset = zeros + (ps if problem.position_offset else 0.0)
    # d(delay) / dz is one sample period; a group that fits delays carries its tangent.
    period = problem.inputs.sample_period
    delay = d_position[..., p + 2 :] * period if delayed else zeros
    rows = jnp.concatenate([d_position[..., : p + 2] * chain, offset, zeros, zeros, delay], -1)
    rows = rows * problem.weight[..., None]
    s = problem.segments
    last = jnp.where(jnp.arange(s) < s - 1, 1.0, 0.0)[:, None]
    none = jnp.zeros((s, 1))
    delay_end = d_end[:, p + 2 :] * period if delayed else none
    step_q = jnp.concatenate(
        [d_position[:, -1, : p + 2] * chain, none, -ps + none, none, delay[:, -1]], -1
    )
    step_v = jnp.concatenate([d_end[:, : p + 2] * chain, none, none, -vs + none, delay_end], -1)
    gaps = (
        jnp.stack([step_q * problem.continuity_position, step_v * problem.continuity_velocity], 1)
        * last[:, :, None]
    )
    pad = lambda g: jnp.concatenate([g, jnp.zeros(1)])
    r = jnp.concatenate([errors, jnp.stack([pad(gap_q), pad(gap_v)], 1)], 1)
    blocks = finite(jnp.concatenate([rows, gaps], 1), 0.0)
    return TrialBlocks(position, r, blocks, jnp.asarray(columns))


def linearise(x, param: Parameterisation, problems, groups_: tuple[Group, ...], layout: Layout):
    """Every trial's `TrialBlocks` at x (physical then nuisance, unconstrained)."""
    shared, parts = split(x, param, layout)
    p, n = shared.shape[0], x.shape[0]
    bases = np.cumsum((p,) + layout.sizes)
    out: list = [None] * len(problems)
    for group in groups_:
        starts = [problems[i].nuisance(parts[i]) for i, _, _ in group.members]
        q0 = jnp.concatenate([s["initial_position"] for s in starts])
        v0 = jnp.concatenate([s["initial_velocity"] for s in starts])
        delays = _segment_delays(starts, group)
        (position, end), (d_position, d_end) = _simulate_group(
            shared, (q0, v0, delays), group, param, layout
        )
        for i, first, count in group.members:
            rows = slice(first, first + count)
            columns = _columns(p, int(bases[i]), problems[i], n)
            out[i] = _trial_blocks(
                problems[i], parts[i], position[rows], end[rows], d_position[rows], d_end[rows],
                columns, group.has_delay,
            )  # fmt: skip
    return tuple(out)


def normal_equations(blocks: tuple[TrialBlocks, ...], n: int):
    """cost = r^T r / 2, g = J^T r [n] and H = J^T J [n, n] from the blocks."""
    h = jnp.zeros((n + 1, n + 1))
    g = jnp.zeros(n + 1)
    cost = jnp.zeros(())
    for b in blocks:
        c = b.columns
        h = h.at[c[:, :, None], c[:, None, :]].add(jnp.einsum("krp,krq->kpq", b.blocks, b.blocks))
        g = g.at[c].add(jnp.einsum("krp,kr->kp", b.blocks, b.residuals))
        cost = cost + 0.5 * jnp.sum(b.residuals**2)
    return cost, g[:n], h[:n, :n]


def dense_rows(b: TrialBlocks, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A trial's Jacobian rows [segments, rows, n] and residuals [segments, rows] (numpy)."""
    blocks, columns = np.asarray(b.blocks), np.asarray(b.columns)
    s, r, m = blocks.shape
    dense = np.zeros((s, r, n + 1))
    for j in range(m):
        np.add.at(
            dense,
            (np.arange(s)[:, None], np.arange(r)[None, :], columns[:, j, None]),
            blocks[:, :, j],
        )
    return dense[..., :n], np.asarray(b.residuals)
