"""tune(joint, task) -> TunedGains: gains by projected gradient through `diffsim.simulate`.

The optimiser works on gains divided by their upper bounds (so every coordinate is of order
one) and minimises the task's objective over the passivity polyhedron

    K_p (T/2 + T_d) + K_d <= b - delta,   lower <= gains <= upper

(K_d >= 0, so |K_d| = K_d and the set is one half-space cut by a box) with jaxopt's
`ProjectedGradient` (FISTA with backtracking). The projection onto half-space ∩ box is in
closed form: x* = clip(x - lambda a, lower, upper) with lambda >= 0 the root, found by
bisection, of a . x*(lambda) = c (a monotone piecewise-linear function). Coupled stability for
each human stiffness and the torque and velocity limits are smooth penalties; all of them are
checked afterwards with the exact root test and a fresh simulation.

With parameter samples (a posterior) the objective is the mean over the samples (`vmap`),
the passivity constraint uses the (1 - fraction) quantile of the damping, so it holds for at
least `fraction` of the samples, and the verification reports, per constraint, the
fraction of samples that satisfy it and which did not. The samples are laid along a 1-D
device mesh (padded to a multiple of the devices with rows that weigh zero), so each device
simulates its share.

The solver's loop is jaxopt's `run` loop cut into jitted stretches of one compiled body; between
stretches, every `checkpoint_every` iterations, the iterate and the solver state are written
atomically (`tune._checkpoint`), and `resume=True` continues from them with the iterates an
uninterrupted run takes, bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jaxtyping import Array, Float

import diffsim
from diffsim._batch import batch_mesh, gather, shard_batch, shard_padded
from diffsim._files import jsonable
from diffsim.documents.gains import VERSION as GAINS_VERSION

from . import _objectives as O
from ._checkpoint import fingerprint, read_checkpoint, write_checkpoint
from ._jaxopt import jaxopt
from ._passivity import passivity_margin
from ._stability import margins as stability_margins
from ._stability import spectral_radius

HUMAN_STIFFNESS = (100.0, 1000.0, 10000.0)
_TOL = 1e-7  # of jaxopt's error, the change of the normalised iterate per step


@dataclasses.dataclass(frozen=True)
class TunedGains:
    """What `tune` found and how it checked it (plain floats, JSON-ready via `gains_document`).

    gains, baseline: name -> value [SI]; performance, baseline_performance: the task's metrics
    (mean over samples when robust); constraints: every constraint's margin and verdict;
    robust: sample counts, fractions and violating sample indices (None without samples);
    history: objective per iteration; traces: before/after trajectories for the report.
    """

    structure: str
    task: str
    sample_period: float
    kind: str
    gains: dict[str, float]
    baseline: dict[str, float]
    performance: dict[str, float]
    baseline_performance: dict[str, float]
    constraints: dict[str, Any]
    robust: dict[str, Any] | None
    optimiser: dict[str, Any]
    traces: dict[str, list[float]]


def batch_joints(
    joint: diffsim.Joint, samples: Float[Array, "n p"], names: Sequence[str]
) -> diffsim.Joint:
    """A `Joint` whose leaves carry a leading sample axis: `joint` with `names` set per row."""
    samples = jnp.asarray(samples)
    return jax.vmap(lambda row: diffsim.replace(joint, **dict(zip(names, row, strict=True))))(
        samples
    )


def default_bounds(
    structure: str, joint: diffsim.Joint, task: O.Task, damping: float
) -> dict[str, tuple[float, float]]:
    """Gain boxes: K_p up to the passive limit, K_d up to b, K_f up to twice the friction,
    admittance terms within a decade of the targets."""
    period = task.inputs.sample_period
    delay = joint.drive.delay * period
    friction = float(joint.coulomb + joint.reflected_coulomb) + float(joint.static)
    k_star = task.target_stiffness or 2 * damping / period / 4
    c_star = task.target_damping or damping
    box = {
        "kp": (0.0, 2 * damping / (period + 2 * delay)),
        "kd": (0.0, damping),
        "kf": (0.0, max(2 * friction, 1e-6)),
        "admittance_stiffness": (0.1 * k_star, 10 * k_star),
        "admittance_damping": (0.1 * c_star, 10 * c_star),
    }
    return {name: box[name] for name in O.STRUCTURES[structure]}


def project_halfspace_box(x, a, c, lower, upper, iterations: int = 60):
    """Euclidean projection of x onto {a . y <= c} ∩ [lower, upper] (a >= 0), in closed form
    up to a bisection on the multiplier; returns a point that satisfies a . y <= c."""
    inside = jnp.clip(x, lower, upper)

    def at(lam):
        return jnp.clip(x - lam * a, lower, upper)

    # At lam_max every coordinate with a > 0 is at its lower bound: the most a . y can drop.
    lam_max = jnp.max(jnp.where(a > 0, (x - lower) / jnp.where(a > 0, a, 1.0), 0.0)) + 1.0

    def bisect(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        feasible = a @ at(mid) <= c
        return jnp.where(feasible, lo, mid), jnp.where(feasible, mid, hi)

    _, hi = jax.lax.fori_loop(0, iterations, bisect, (jnp.zeros(()), lam_max))
    return jnp.where(a @ inside <= c, inside, at(hi))


def tune(
    joint: diffsim.Joint,
    task: O.Task,
    *,
    structure: str = "pd",
    baseline: Mapping[str, float] | None = None,
    samples: Float[Array, "n p"] | None = None,
    names: Sequence[str] | None = None,
    margin: float = 0.0,
    human_stiffness: Sequence[float] = HUMAN_STIFFNESS,
    human_damping: float = 0.0,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    fraction: float = 0.99,
    maxiter: int = 100,
    stability_weight: float = 1e3,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_every: int = 10,
    resume: bool = False,
    mesh: Mesh | None = None,
    say: Callable[[str], None] = print,
) -> TunedGains:
    """Tune a controller's gains for a task.

    Args:
        joint: the identified (nominal) plant.
        task: the trial and targets (`tune.Task`).
        structure: "pd", "friction_feedforward" or "admittance" (an admittance over a PD).
        baseline: the gains to start from and compare with (defaults: see `default_baseline`).
        samples, names: parameter samples [n, p] (a posterior) and their parameter names:
            the robust path. The objective is their mean; constraints hold for `fraction`.
        margin: passivity margin delta [N m s/rad]: K_p (T/2 + T_d) + K_d <= b - delta.
        human_stiffness: K_h [N m/rad] the coupled loop must be stable against.
        human_damping: B_h [N m s/rad] of the human model (0: a pure spring, the worst case).
        bounds: name -> (lower, upper) overriding `default_bounds`.
        fraction: share of samples the constraints must hold for.
        maxiter: projected-gradient iterations.
        stability_weight: weight of the penalty on log|z|_max > 0.
        checkpoint: `.npz` the optimiser's state is written to (atomically) every
            `checkpoint_every` iterations and at the end; `resume` continues from it, with
            the iterates an uninterrupted run would have taken.
        mesh: the 1-D device mesh the samples are sharded over (default: all devices).
        say: where checkpoint messages go.

    Raises:
        diffsim.InputError: no gains are passive with this damping and margin.
    """
    gain_names = tuple(O.STRUCTURES[structure])
    period = task.inputs.sample_period
    delay_samples = joint.drive.delay
    delay = delay_samples * period
    if structure == "admittance" and task.kind != "impedance":
        raise diffsim.InputError(
            "the admittance controller is tuned for task 'impedance' only", parameter="task"
        )
    joints, damping = _joints_and_damping(joint, samples, names_of(samples, names), fraction)
    if not damping - margin > 0:
        raise diffsim.InputError(
            f"parameter 'damping': b = {damping:.6g} leaves no passive gains with margin {margin}"
        )
    box = default_bounds(structure, joint, task, damping - margin)
    box.update(bounds or {})
    lower = np.array([box[n][0] for n in gain_names])
    upper = np.array([box[n][1] for n in gain_names])
    scale = np.where(upper > 0, upper, 1.0)
    a = np.zeros(len(gain_names))
    a[gain_names.index("kp")] = (period / 2 + delay) * scale[gain_names.index("kp")]
    a[gain_names.index("kd")] = scale[gain_names.index("kd")]
    # A hair inside, so rounding never leaves the tuned point on the wrong side.
    c = (damping - margin) * (1 - 1e-9)
    start = dict(default_baseline(structure, joint, task) if baseline is None else baseline)

    x_start = np.array([start[n] for n in gain_names]) / scale
    mesh = batch_mesh() if mesh is None else mesh
    spread, weights = _spread(joints, samples is not None, mesh)
    problem = _Problem(
        spread,
        weights,
        task,
        jnp.asarray(scale),
        jnp.asarray(a),
        jnp.asarray(c),
        (jnp.asarray(lower / scale), jnp.asarray(upper / scale)),
        jnp.asarray(float(human_damping)),
    )
    options = _Options(structure, tuple(float(k) for k in human_stiffness), float(stability_weight))
    if maxiter < 1 or checkpoint_every < 1:
        raise ValueError("maxiter and checkpoint_every must be at least 1")
    x, state, reference, resumed_from = _optimise(
        jnp.asarray(x_start),
        problem,
        options,
        maxiter,
        checkpoint=checkpoint,
        every=checkpoint_every,
        resume=resume,
        say=say,
    )
    x, reference = np.asarray(x), float(reference)
    iterations, error = int(state.iter_num), float(state.error)

    def gains_of(x):
        return dict(zip(gain_names, x * scale, strict=True))

    tuned = {n: float(v) for n, v in gains_of(np.asarray(x)).items()}
    report = verify(
        joint,
        joints if samples is not None else None,
        task,
        structure,
        tuned,
        margin=margin,
        human_stiffness=human_stiffness,
        human_damping=human_damping,
        mesh=mesh,
    )
    base_report = verify(
        joint,
        joints if samples is not None else None,
        task,
        structure,
        start,
        margin=margin,
        human_stiffness=human_stiffness,
        human_damping=human_damping,
        mesh=mesh,
    )
    return TunedGains(
        structure=structure,
        task=task.kind,
        sample_period=period,
        kind=joint.kind,
        gains=tuned,
        baseline={n: float(start[n]) for n in gain_names},
        performance=report["performance"],
        baseline_performance=base_report["performance"],
        constraints=report["constraints"],
        robust=report["robust"],
        optimiser={
            "method": "jaxopt.ProjectedGradient",
            "iterations": iterations,
            "error": error,
            "resumed_from_iteration": resumed_from,
            "objective_scale": reference,
            "passivity_damping_used": damping,
            "bounds": {n: list(box[n]) for n in gain_names},
        },
        traces=_traces(joint, task, structure, start, tuned),
    )


def batch_terms(structure: str, gains, joints: diffsim.Joint, task: O.Task) -> dict:
    """`evaluate` for every joint of a batch (leading axis) under one set of gains."""
    controller = O.build_controller(structure, gains)
    return jax.vmap(lambda j: O.evaluate(j, controller, task))(joints)


_batch_terms = jax.jit(batch_terms, static_argnames="structure")


def _radii(kp, kd, joints, task, human_stiffness, human_damping):
    """|z|max per joint of the batch (rows) and per human stiffness (columns)."""

    def rho(j, kh):
        return spectral_radius(
            kp,
            kd,
            j.total_inertia,
            j.total_damping,
            task.inputs.sample_period,
            human_stiffness=kh,
            human_damping=human_damping,
            delay_samples=j.drive.delay,
        )

    kh = jnp.asarray(human_stiffness)
    return jax.vmap(lambda j: jax.vmap(lambda k: rho(j, k))(kh))(joints)


_jit_radii = jax.jit(_radii, static_argnames="human_stiffness")


class _Problem(NamedTuple):
    """The arrays an optimisation depends on (a pytree, traced by the jitted steps)."""

    joints: diffsim.Joint  # leading sample axis, maybe padded and sharded
    weights: Float[Array, " samples"]  # 1 per sample, 0 per padding row
    task: O.Task
    scale: Float[Array, " gains"]
    a: Float[Array, " gains"]
    c: Float[Array, ""]
    bounds: tuple[Float[Array, " gains"], Float[Array, " gains"]]
    human_damping: Float[Array, ""]


class _Options(NamedTuple):
    """The static options (hashable: one compiled step per structure and shapes)."""

    structure: str
    human_stiffness: tuple[float, ...]
    stability_weight: float


def _objective(problem: _Problem, options: _Options):
    """x (gains / scale) -> the weighted mean objective over the samples plus the stability
    penalty (padding rows weigh zero)."""
    names = O.STRUCTURES[options.structure]
    w = problem.weights

    def raw(x):
        g = dict(zip(names, x * problem.scale, strict=True))
        terms = batch_terms(options.structure, g, problem.joints, problem.task)
        radii = _radii(
            g["kp"],
            g["kd"],
            problem.joints,
            problem.task,
            options.human_stiffness,
            problem.human_damping,
        )
        excess = jnp.sum(w[:, None] * jnp.maximum(jnp.log(radii), 0.0))
        penalty = options.stability_weight * excess / (jnp.sum(w) * radii.shape[1])
        return jnp.sum(w * terms["objective"]) / jnp.sum(w) + penalty

    return raw


def _solver(problem: _Problem, options: _Options, reference):
    raw = _objective(problem, options)
    return jaxopt.ProjectedGradient(
        fun=lambda x: raw(x) / reference,
        projection=lambda x, _: project_halfspace_box(x, problem.a, problem.c, *problem.bounds),
        tol=_TOL,
    )


@functools.partial(jax.jit, static_argnames="options")
def _start(x0, problem: _Problem, options: _Options):
    """The projected start, the objective scale, and the state after the first step (as
    jaxopt's `run` unrolls it, so the loop's carry has the update's types)."""
    x0 = project_halfspace_box(x0, problem.a, problem.c, *problem.bounds)
    # Normalise by the start's objective so the line search starts at the right scale.
    reference = _objective(problem, options)(x0)
    reference = jnp.where(reference > 0, reference, 1.0)
    solver = _solver(problem, options, reference)
    x, state = solver.update(x0, solver.init_state(x0, None), None)
    return x, state, reference


@functools.partial(jax.jit, static_argnames="options")
def _advance(x, state, reference, until, problem: _Problem, options: _Options):
    """Projected-gradient steps until iteration `until` or convergence (jaxopt's `run` loop,
    cut where a checkpoint is due): one compiled body, so the cuts change no bit."""
    solver = _solver(problem, options, reference)

    def going(carry):
        return (carry[1].iter_num < until) & (carry[1].error > _TOL)

    return jax.lax.while_loop(going, lambda carry: tuple(solver.update(*carry, None)), (x, state))


def _optimise(x0, problem, options, maxiter, *, checkpoint, every, resume, say):
    """Run to `maxiter` iterations or convergence, from a checkpoint when resuming, writing
    one every `every` iterations. Returns (x, state, reference, resumed_from)."""
    key = None if checkpoint is None else fingerprint(x0, problem, options)
    if resume:
        if checkpoint is None:
            raise diffsim.InputError("resume needs a checkpoint file", parameter="resume")
        template = jax.eval_shape(_start, x0, problem, options)
        x, state, reference = read_checkpoint(checkpoint, template, key)
        say(f"resuming tuning at iteration {int(state.iter_num)} from {checkpoint}")
    else:
        x, state, reference = _start(x0, problem, options)
    resumed_from = int(state.iter_num) if resume else 0
    step = every if checkpoint is not None else maxiter
    while (done := int(state.iter_num)) < maxiter and float(state.error) > _TOL:
        until = min(maxiter, (done // step + 1) * step)
        x, state = _advance(x, state, reference, jnp.asarray(until), problem, options)
        # A diverged simulation leaves NaN gains: nothing to resume from, keep the last good one.
        if checkpoint is not None and np.all(np.isfinite(np.asarray(x))):
            write_checkpoint(checkpoint, (x, state, reference), key)
            say(f"checkpoint: iteration {int(state.iter_num)} of {maxiter} -> {checkpoint}")
    return x, state, reference, resumed_from


def _spread(joints, robust: bool, mesh: Mesh):
    """(joints, weights): the samples padded and sharded over the mesh when robust and there
    are several devices; weight 1 per sample, 0 per padding row."""
    sharded = robust and mesh.devices.size > 1
    n = int(np.shape(jax.tree.leaves(joints)[0])[0])
    if sharded:
        joints, n = shard_padded(joints, mesh)
    rows = int(np.shape(jax.tree.leaves(joints)[0])[0])
    weights = jnp.where(jnp.arange(rows) < n, 1.0, 0.0)
    return joints, shard_batch(weights, mesh) if sharded else weights


def names_of(samples, names):
    if samples is None:
        return None
    if names is None or len(names) != np.shape(samples)[1]:
        raise ValueError("samples [n, p] need p parameter names")
    return tuple(names)


def _joints_and_damping(joint, samples, names, fraction):
    if samples is None:
        joints = jax.tree.map(lambda leaf: jnp.asarray(leaf)[None], joint)
        return joints, float(joint.total_damping)
    joints = batch_joints(joint, samples, names)
    b = np.asarray(joints.total_damping)
    # The (1 - fraction) quantile from below: at least `fraction` of samples have b >= it.
    return joints, float(np.quantile(b, 1.0 - fraction, method="lower"))


def default_baseline(structure: str, joint: diffsim.Joint, task: O.Task) -> dict[str, float]:
    """A hand-tuned starting point: for `track` half the passive stiffness and no damping or
    feed-forward; for `impedance` the targets set directly as gains (Elery's open-loop
    impedance), ignoring the joint's own damping."""
    period = task.inputs.sample_period
    b = float(joint.total_damping)
    if task.kind == "track":
        gains = {"kp": 0.5 * 2 * b / period, "kd": 0.0, "kf": 0.0}
    else:
        gains = {"kp": task.target_stiffness, "kd": task.target_damping, "kf": 0.0}
        if structure == "admittance":
            gains = {
                "admittance_stiffness": task.target_stiffness,
                "admittance_damping": task.target_damping,
                "kp": 0.5 * 2 * b / period,
                "kd": 0.0,
            }
    return {n: gains[n] for n in O.STRUCTURES[structure]}


def verify(
    joint: diffsim.Joint,
    joints: diffsim.Joint | None,
    task: O.Task,
    structure: str,
    gains: Mapping[str, float],
    *,
    margin: float = 0.0,
    human_stiffness: Sequence[float] = HUMAN_STIFFNESS,
    human_damping: float = 0.0,
    mesh: Mesh | None = None,
) -> dict[str, Any]:
    """Check gains in a fresh simulation and with the exact root test (the samples sharded
    over `mesh`, all devices by default).

    Returns {"performance": metrics of the nominal joint (and `mean_objective` over samples),
    "constraints": name -> {margin, unit, ok}, "robust": per-constraint fractions and
    violating sample indices, or None}.
    """
    period = task.inputs.sample_period
    delay_samples = joint.drive.delay
    arrays = {k: jnp.asarray(float(v)) for k, v in gains.items()}
    one = jax.tree.map(lambda leaf: jnp.asarray(leaf)[None], joint)
    nominal = {k: float(v[0]) for k, v in _batch_terms(structure, arrays, one, task).items()}
    kp, kd = gains["kp"], gains["kd"]
    b = float(joint.total_damping)
    passive = float(passivity_margin(kp, kd, b, period, delay=delay_samples * period))
    constraints: dict[str, Any] = {
        "passivity": {
            "margin": passive - margin,
            "unit": O.gain_unit("kd", joint.kind),
            "ok": passive - margin >= 0,
            "required_margin": margin,
        }
    }
    for kh in human_stiffness:
        m = stability_margins(
            kp,
            kd,
            float(joint.total_inertia),
            b,
            period,
            human_stiffness=kh,
            human_damping=human_damping,
            delay_samples=delay_samples,
        )
        constraints[f"stability_kh_{kh:g}"] = {
            "human_stiffness": kh,
            "margin": 1.0 - m["spectral_radius"],
            "unit": "1 - |z|max",
            "ok": m["spectral_radius"] < 1.0,
            **m,
        }
    for name, peak, limit in (
        ("torque_limit", nominal["peak_torque"], task.torque_limit),
        ("velocity_limit", nominal["peak_velocity"], task.velocity_limit),
    ):
        if math.isfinite(limit):
            constraints[name] = {"margin": limit - peak, "peak": peak, "ok": peak <= limit}
    for name, bound in _bound_checks(gains).items():
        constraints[name] = bound
    robust = None
    if joints is not None:
        robust = _robust_check(
            joints, structure, task, arrays, margin, human_stiffness, human_damping, mesh
        )
        nominal["mean_objective"] = robust.pop("mean_objective")
        nominal["mean_cost"] = robust.pop("mean_cost")
    return {"performance": nominal, "constraints": constraints, "robust": robust}


def _bound_checks(gains):
    return {
        f"bound_{n}": {"margin": float(v), "ok": v >= 0}
        for n, v in gains.items()
        if n in ("kp", "kd", "kf")
    }


def _robust_check(joints, structure, task, gains, margin, human_stiffness, human_damping, mesh):
    period = task.inputs.sample_period
    delay_samples = joints.drive.delay
    spread, _ = _spread(joints, True, batch_mesh() if mesh is None else mesh)
    n = int(np.shape(joints.total_damping)[0])
    terms = {k: gather(v)[:n] for k, v in _batch_terms(structure, gains, spread, task).items()}
    b = np.asarray(joints.total_damping)
    ok = {
        "passivity": np.asarray(
            passivity_margin(gains["kp"], gains["kd"], b, period, delay=delay_samples * period)
        )
        >= margin
    }
    radii = gather(
        _jit_radii(
            gains["kp"],
            gains["kd"],
            spread,
            task,
            tuple(human_stiffness),
            jnp.asarray(human_damping),
        )
    )[:n]
    for column, kh in enumerate(human_stiffness):
        ok[f"stability_kh_{kh:g}"] = radii[:, column] < 1
    if math.isfinite(task.torque_limit):
        ok["torque_limit"] = np.asarray(terms["peak_torque"]) <= task.torque_limit
    if math.isfinite(task.velocity_limit):
        ok["velocity_limit"] = np.asarray(terms["peak_velocity"]) <= task.velocity_limit
    every = np.all(np.stack(list(ok.values())), axis=0)
    return {
        "samples": int(b.shape[0]),
        "fraction_all": float(np.mean(every)),
        "fractions": {k: float(np.mean(v)) for k, v in ok.items()},
        "violations": {k: np.nonzero(~v)[0].tolist()[:1000] for k, v in ok.items()},
        "mean_objective": float(np.mean(terms["objective"])),
        "mean_cost": float(np.mean(terms["cost"])),
    }


@functools.partial(jax.jit, static_argnames="structure")
def _jit_trajectory(structure, gains, joint, task):
    return O.trajectory(joint, O.build_controller(structure, gains), task)


def _traces(joint, task, structure, baseline, tuned, points: int = 400) -> dict[str, list[float]]:
    """Before/after trajectories, thinned to about `points` samples, for the report."""
    out: dict[str, list[float]] = {}
    n = task.inputs.reference.shape[0]
    every = max(1, n // points)
    out["time"] = np.asarray(task.inputs.time)[::every].tolist()
    key = "reference" if task.kind == "track" else "external"
    out[key] = np.asarray(getattr(task.inputs, key))[::every].tolist()
    for label, gains in (("baseline", baseline), ("tuned", tuned)):
        trajectory = _jit_trajectory(
            structure, {k: jnp.asarray(float(v)) for k, v in gains.items()}, joint, task
        )
        out[f"position_{label}"] = np.asarray(trajectory.position)[::every].tolist()
        out[f"command_{label}"] = np.asarray(trajectory.command)[::every].tolist()
    return out


def gains_document(result: TunedGains, *, extra: Mapping[str, Any] | None = None) -> dict:
    """The GAINS.json document (version 1) of a tuning result."""
    unit = {n: O.gain_unit(n, result.kind) for n in result.gains}
    doc = {
        "version": GAINS_VERSION,
        "controller": result.structure,
        "task": result.task,
        "sample_rate": 1.0 / result.sample_period,
        "gains": {n: {"value": v, "unit": unit[n]} for n, v in result.gains.items()},
        "baseline": {n: {"value": v, "unit": unit[n]} for n, v in result.baseline.items()},
        "constraints": result.constraints,
        "performance": result.performance,
        "baseline_performance": result.baseline_performance,
        "robust": result.robust,
        "optimiser": result.optimiser,
        "traces": result.traces,
    }
    doc.update(extra or {})
    return jsonable(doc)
