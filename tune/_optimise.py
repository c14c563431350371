"""tune(joint, task) -> TunedGains: gains through `diffsim.simulate` that meet every constraint,
or a result that says which constraint could not be met and by how much.

The optimiser (`tune._solver`: an augmented Lagrangian around jaxopt's `ProjectedGradient`)
works on gains divided by their upper bounds and stretched by the objective's curvature at the
start (`tune._problem`), keeps every iterate in the passivity polyhedron

    K_p (T/2 + T_d) + K_d <= b - delta,   lower <= gains <= upper

(projection in closed form), and drives the torque and velocity limits and the coupled-stability
requirements (radius, gain margin, phase margin per human stiffness, `tune._problem`) to
feasibility. The objective is the task's cost alone. Afterwards every constraint is checked
again in a fresh simulation with the exact margins (`tune._verify`); `status` is "feasible"
only when all hold.

With parameter samples (a posterior) the objective is the mean over the samples (`vmap`),
the passivity constraint uses the (1 - fraction) quantile of the damping, the others the
fraction-quantile over samples, and the verification reports per constraint the share of
samples that meet it. Samples lie along a 1-D device mesh (padded rows weigh zero). Past
`Solver.samples` of them the optimiser works on a weighted subset (`tune._subset`: the
lowest-damping samples, the inertia extremes, a stratification by damping); the passivity
quantile and the verification (every share and performance number) use all of them, and
`robust["optimised_over"]` says how many it saw.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jaxtyping import Array, Float

import diffsim
from diffsim._batch import batch_mesh

from . import _objectives as O
from ._loop import SampledLoop
from ._options import Constraints, Solver, default_margin
from ._problem import Problem, Static, constraint_names, curvature, objective_scale, stretch
from ._result import TunedGains
from ._solver import Progress, first_point, solve
from ._subset import Subset, optimise_subset
from ._verify import spread, traces, verify
from ._walking_task import WalkingTask

DEFAULT_CONSTRAINTS, DEFAULT_SOLVER = Constraints(), Solver()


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
    loop = SampledLoop.from_joint(joint, task.inputs.sample_period)
    friction = float(joint.coulomb + joint.reflected_coulomb) + float(joint.static)
    k_star = task.target_stiffness or 2 * damping / task.inputs.sample_period / 4
    c_star = task.target_damping or damping
    box = {
        "kp": (0.0, damping / loop.lag),
        "kd": (0.0, damping),
        "kf": (0.0, max(2 * friction, 1e-6)),
        "admittance_stiffness": (0.1 * k_star, 10 * k_star),
        "admittance_damping": (0.1 * c_star, 10 * c_star),
    }
    return {name: box[name] for name in O.STRUCTURES[structure]}


def default_targets(joint: diffsim.Joint, sample_period: float) -> tuple[float, float]:
    """(k* [N m/rad], c* [N m s/rad]) for the impedance task when none are given: inside the
    passive set, a quarter of the passive stiffness 2 b / T, and 1.25 b."""
    b = float(joint.total_damping)
    return 0.25 * 2 * b / sample_period, 1.25 * b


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


def tune(
    joint: diffsim.Joint | diffsim.leg.LegJoints,
    task: O.Task | WalkingTask,
    *,
    structure: str = "pd",
    baseline: Mapping[str, float] | None = None,
    samples: Float[Array, "n p"] | None = None,
    names: Sequence[str] | None = None,
    constraints: Constraints = DEFAULT_CONSTRAINTS,
    solver: Solver = DEFAULT_SOLVER,
    mesh: Mesh | None = None,
    progress: Callable[[Progress], None] | None = None,
) -> TunedGains:
    """Tune a controller's gains for a task.

    Args:
        joint: the identified (nominal) plant; for a `tune.WalkingTask` the leg's knee and
            ankle (`diffsim.leg.LegJoints`, their total damping b sets the passive sets).
        task: the trial, targets and torque / velocity limits (`tune.Task`), or the gait the
            walking controller's per-state gains are tuned to (`tune.WalkingTask`: structure,
            baseline, samples and mesh do not apply; see `tune._walking_solve`).
        structure: "pd", "friction_feedforward" or "admittance" (an admittance over a PD).
        baseline: the gains to start from and compare with (defaults: `default_baseline`).
        samples, names: parameter samples [n, p] (a posterior) and their parameter names:
            the robust path. The objective is their mean; constraints hold for a share.
        constraints: passivity margin, stability requirement, share, gain boxes.
        solver: iterations, tolerance, checkpoints.
        mesh: the 1-D device mesh the samples are sharded over (default: all devices).
        progress: called after each iteration with a `tune.Progress` (iteration, objective,
            constraint violation, and a note when a checkpoint is written or read).

    Raises:
        diffsim.InputError: no gains are passive with this damping and margin, or the
            structure does not fit the task (messages name the parameter).
    """
    if isinstance(task, WalkingTask):
        unused = {"structure": structure != "pd", "baseline": baseline is not None}
        unused |= {"samples": samples is not None, "mesh": mesh is not None}
        unused["constraints.bounds"] = bool(constraints.bounds)
        for name, given in unused.items():
            if given:
                raise diffsim.InputError(
                    f"the walking task takes no {name}", parameter=name.split(".")[-1]
                )
        from . import _walking_solve  # the leg and MuJoCo MJX: only when a walk is tuned

        return _walking_solve.tune_walking(joint, task, constraints, solver, progress)
    if constraints.human_damping:
        raise diffsim.InputError(
            "human_damping is used by the walking task only (the stability requirement of "
            f"task {task.kind!r} couples a pure spring)",
            parameter="human_damping",
        )
    gain_names = tuple(O.STRUCTURES[structure])
    period = task.inputs.sample_period
    if structure == "admittance" and task.kind != "impedance":
        raise diffsim.InputError(
            "the admittance controller is tuned for task 'impedance' only", parameter="task"
        )
    joints, damping = _joints_and_damping(joint, samples, names, constraints.fraction)
    margin = (
        default_margin(joint.total_damping) if constraints.margin is None else constraints.margin
    )
    if not damping - margin > 0:
        raise diffsim.InputError(
            f"parameter 'damping': b = {damping:.6g} leaves no passive gains with margin {margin}"
        )
    box = default_bounds(structure, joint, task, damping - margin)
    box.update(dict(constraints.bounds))
    lower = np.array([box[n][0] for n in gain_names])
    upper = np.array([box[n][1] for n in gain_names])
    lag = SampledLoop.from_joint(joint, period).lag
    # A hair inside, so rounding never leaves the tuned point on the wrong side.
    c = (damping - margin) * (1 - 1e-9)
    start = dict(default_baseline(structure, joint, task) if baseline is None else baseline)
    gains_start = np.array([start[n] for n in gain_names])
    mesh = batch_mesh() if mesh is None else mesh
    subset = _subset(joints, samples, solver, constraints.fraction)
    rows, weights = spread(_take(joints, subset), samples is not None, mesh, _weights(subset))
    static = Static(
        structure,
        constraints.stability,
        float(constraints.fraction) if samples is not None else 1.0,
        len(subset.indices) if subset is not None else 1,
        float(task.torque_limit),
        float(task.velocity_limit),
    )

    def scaled(scale, reference=None):
        """The problem in coordinates x = gains / scale, and the baseline there."""
        a = np.zeros(len(gain_names))
        a[gain_names.index("kp")] = lag * scale[gain_names.index("kp")]
        a[gain_names.index("kd")] = scale[gain_names.index("kd")]
        bounds = (jnp.asarray(lower / scale), jnp.asarray(upper / scale))
        problem = Problem(
            rows,
            weights,
            task,
            jnp.asarray(scale),
            jnp.asarray(a),
            jnp.asarray(c),
            bounds,
            jnp.ones(()) if reference is None else reference,
        )
        return problem, jnp.asarray(gains_start / scale)

    # Box units first; then each coordinate stretched by sqrt of f's curvature where the
    # iterates begin (`tune._problem.curvature`), so the first-order steps move every gain.
    problem, x_start = scaled(np.where(upper > 0, upper, 1.0))
    reference = objective_scale(x_start, problem, static)
    problem = problem._replace(reference=reference)
    h = curvature(first_point(x_start, problem, static), problem, static)
    problem, x_start = scaled(np.asarray(problem.scale) / stretch(h), reference)
    scale = np.asarray(problem.scale)
    outcome = solve(x_start, problem, static, solver, constraint_names(static), progress)

    def gains_of(x):
        return {n: float(v) for n, v in zip(gain_names, np.asarray(x) * scale, strict=True)}

    check = dict(
        margin=margin,
        stability=constraints.stability,
        bounds=box,
        fraction=constraints.fraction,
        mesh=mesh,
    )
    robust_joints = joints if samples is not None else None
    tuned = gains_of(outcome.x)
    report = verify(joint, robust_joints, task, structure, tuned, **check)
    picked_best = False
    if not np.array_equal(outcome.best_x, outcome.x):
        # The best point met at a multiplier update (feasible with the least objective, else
        # the least violating), when the fresh check ranks it above the last iterate.
        best = verify(joint, robust_joints, task, structure, gains_of(outcome.best_x), **check)
        if _rank(best) < _rank(report):
            tuned, report = gains_of(outcome.best_x), best
            picked_best = True
    base = verify(joint, robust_joints, task, structure, start, **check)
    baseline_gains = {n: float(start[n]) for n in gain_names}
    warnings = _warnings(outcome, report, base, solver)
    if picked_best:
        warnings.append(
            "the optimiser's last point ranks below the best point it met at a multiplier "
            "update (feasible with a lower objective, or less violating): the gains are that "
            "point"
        )
    moved_start = not np.allclose(outcome.start, np.asarray(x_start))
    if moved_start:
        warnings.append(
            "the baseline misses a constraint: the optimiser started from the first feasible "
            "point on the way to it from zero gains ("
            + ", ".join(f"{n} {v:.4g}" for n, v in gains_of(outcome.start).items())
            + ")"
        )
    need = _tracking_torque(joint, task)
    if need is not None and need > task.torque_limit:
        warnings.append(
            f"tracking the reference exactly takes a peak of {need:.3g} N m from inertia and "
            f"viscous damping alone (I |q''_ref + (b/I) q'_ref|), above the torque limit "
            f"{task.torque_limit:g}: no gains within the limit track it closely"
        )
    need = _impedance_torque(joint, task)
    if need is not None and need > task.torque_limit:
        warnings.append(
            f"rendering k* {task.target_stiffness:.4g} and c* {task.target_damping:.4g} against "
            f"this chirp takes a peak command of about {need:.3g} N m (|k* q + (c* - b) q'| "
            f"along the target impedance's own motion), above the torque limit "
            f"{task.torque_limit:g}: no gains within the limit render it (a smaller "
            "amplitude, or a larger limit)"
        )
    if _feasible(base) and _objective(base) < _objective(report):
        warnings.append(
            "the baseline meets every constraint and has the lower objective: kept as the "
            "result (the optimiser ended at a worse point; see optimiser.stop)"
        )
        tuned, report = dict(baseline_gains), base
    warnings += _outside_subset(report, subset)
    feasible = _feasible(report)
    return TunedGains(
        structure=structure,
        task=task.kind,
        objective_name=O.OBJECTIVE_NAMES[task.kind],
        sample_period=period,
        kind=joint.kind,
        status="feasible" if feasible else "infeasible",
        binding=None if feasible else _worst(report),
        gains=tuned,
        baseline=baseline_gains,
        performance=report["performance"],
        baseline_performance=base["performance"],
        constraints=report["constraints"],
        baseline_constraints=base["constraints"],
        robust=_with_subset(report["robust"], subset),
        optimiser={
            "method": "augmented Lagrangian around jaxopt.ProjectedGradient",
            "iterations": outcome.iterations,
            "maxiter": solver.maxiter,
            "residual": outcome.residual,
            "residual_definition": "||x - P(x - grad L(x))||, x = gains / scale (the upper "
            "bounds over sqrt of the objective's curvature at the start: the coordinates "
            "scales), L = objective / the start's objective + augmented-Lagrangian terms",
            "scales": {n: float(v) for n, v in zip(gain_names, scale, strict=True)},
            "complementarity": outcome.complementarity,
            "complementarity_definition": "max_i |max(g_i, -lambda_i / mu)| (0 at a KKT point)",
            "start": gains_of(outcome.start),
            "tol": solver.tol,
            "converged": outcome.converged,
            "stop": outcome.stop,
            "max_violation": outcome.max_violation,
            "multipliers": outcome.multipliers,
            "penalty_parameter": outcome.mu,
            "multiplier_updates": outcome.updates,
            "resumed_from_iteration": outcome.resumed_from,
            "objective_scale": float(problem.reference),
            "passivity_damping_used": damping,
            "passivity_margin": margin,
            "min_gain_margin_db": constraints.stability.min_gain_margin_db,
            "min_phase_margin_deg": constraints.stability.min_phase_margin_deg,
            "bounds": {n: list(box[n]) for n in gain_names},
        },
        warnings=tuple(warnings),
        traces=traces(joint, task, structure, start, tuned),
    )


def _tracking_torque(joint, task: O.Task) -> float | None:
    """max |I q''_ref + b q'_ref| [N m] of a track task's reference (finite differences);
    None for other tasks."""
    if task.kind != "track":
        return None
    period = task.inputs.sample_period
    q = np.asarray(task.inputs.reference, dtype=float)
    v = np.gradient(q, period)
    a = np.gradient(v, period)
    return float(np.max(np.abs(float(joint.total_inertia) * a + float(joint.total_damping) * v)))


def _impedance_torque(joint, task: O.Task) -> float | None:
    """max |k* q + (c* - b) q'| [N m] along the motion the target impedance itself makes under
    an impedance task's external torque (a joint of the plant's inertia, damping c* and a
    spring k*, simulated with the task's step): the command that renders the target on the
    linear part of the plant, before friction and gravity; None for other tasks."""
    if task.kind != "impedance":
        return None
    target = diffsim.Joint(inertia=float(joint.total_inertia), damping=task.target_damping)
    spring = diffsim.controllers.PD(task.target_stiffness, 0.0)
    motion = diffsim.simulate(target, spring, task.inputs, substeps=task.substeps)
    b = float(joint.total_damping)
    command = task.target_stiffness * motion.position + (task.target_damping - b) * motion.velocity
    return float(jnp.max(jnp.abs(command)))


def _rank(report) -> tuple[int, float]:
    """Feasible before infeasible; then the lower objective, or the smaller worst violation."""
    if _feasible(report):
        return 0, _objective(report)
    name, margin = _worst(report)
    return 1, -margin / _scale_of(report, name)


def _objective(report) -> float:
    p = report["performance"]
    return p.get("mean_objective", p["objective"])


def _violations(report) -> dict[str, float]:
    """Constraint -> margin of those that fail (over samples: share short of the fraction)."""
    out = {n: c["margin"] for n, c in report["constraints"].items() if not c["ok"]}
    robust = report["robust"]
    if robust:
        for n, share in robust["fractions"].items():
            if share < robust["fraction"] and n not in out:
                out[f"{n} (share of samples)"] = share - robust["fraction"]
    return out


def _feasible(report) -> bool:
    return not _violations(report)


def _worst(report) -> tuple[str, float]:
    """(name, margin) of the worst violated constraint, else of the tightest one."""
    bad = _violations(report)
    pool = bad or {n: c["margin"] for n, c in report["constraints"].items()}
    name = min(pool, key=lambda n: pool[n] / _scale_of(report, n))
    return name, float(pool[name])


def _scale_of(report, name) -> float:
    """A constraint's margin relative to its limit, so the worst is comparable across units."""
    c = report["constraints"].get(name, {})
    return float(c.get("limit") or c.get("required") or 1.0) or 1.0


def _warnings(outcome, report, base, solver: Solver) -> list[str]:
    out = []
    if not outcome.converged:
        out.append(
            f"not converged ({outcome.stop}) after {outcome.iterations} iterations: residual "
            f"{outcome.residual:.3g} (tol {solver.tol:g}), largest violation "
            f"{outcome.max_violation:.3g}; raise maxiter, or resume from the checkpoint"
        )
    active = [n[len("bound_") :] for n, c in report["constraints"].items() if c.get("active")]
    if active:
        out.append(
            f"{', '.join(active)} ended at a bound of its box: the box, not the objective, set it"
        )
    if _objective(report) > _objective(base):
        why = _violations(base)
        reason = (
            f"the baseline violates {', '.join(sorted(why))}"
            if why
            else "the optimiser did not reach the baseline's objective"
        )
        out.append(
            f"the tuned objective {_objective(report):.6g} is above the baseline's "
            f"{_objective(base):.6g}: {reason}"
        )
    return out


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
    joints = batch_joints(joint, samples, names_of(samples, names))
    b = np.asarray(joints.total_damping)
    # The (1 - fraction) quantile from below: at least `fraction` of samples have b >= it.
    return joints, float(np.quantile(b, 1.0 - fraction, method="lower"))


def _subset(joints, samples, solver: Solver, fraction: float) -> Subset | None:
    """The samples the optimiser works on (`tune._subset`); None without samples."""
    if samples is None:
        return None
    b, inertia = np.asarray(joints.total_damping), np.asarray(joints.total_inertia)
    return optimise_subset(b, inertia, solver.samples, fraction)


def _take(joints, subset: Subset | None):
    if subset is None or len(subset.indices) == np.shape(np.asarray(joints.total_damping))[0]:
        return joints
    return jax.tree.map(lambda leaf: jnp.asarray(leaf)[subset.indices], joints)


def _weights(subset: Subset | None):
    return None if subset is None else subset.weights


def _with_subset(robust, subset: Subset | None):
    """The verification's report over all samples, and which ones the optimiser saw."""
    if robust is None or subset is None:
        return robust
    optimised = {"samples": len(subset.indices), "of": robust["samples"], "chosen": subset.chosen}
    return {**robust, "optimised_over": optimised}


def _outside_subset(report, subset: Subset | None) -> list[str]:
    """A constraint whose share falls short over all samples only at samples the optimiser
    did not see: say so (the verdict and the binding constraint come from all samples)."""
    robust = report["robust"]
    if robust is None or subset is None or len(subset.indices) == robust["samples"]:
        return []
    seen = set(subset.indices.tolist())
    out = []
    for name, share in robust["fractions"].items():
        unseen = [i for i in robust["violations"][name] if i not in seen]
        if share < robust["fraction"] and unseen:
            out.append(
                f"{name} holds for {100 * share:.2f} % of all {robust['samples']} samples, short "
                f"of {100 * robust['fraction']:g} %; the optimiser worked on "
                f"{len(seen)} of them and {len(unseen)} of the failing samples (first "
                f"{unseen[0]}) were not among those (a larger solver `samples` sees them)"
            )
    return out
