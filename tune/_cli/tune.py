"""`diffsim tune`: gains by gradient through the simulator, inside the passive and stable set."""

from __future__ import annotations

import argparse
import sys

from .passivity import floats

HELP = "tune PD / feed-forward / admittance gains through the simulator (passive, stable, robust)"
COMPILES = True  # runs JAX programs: the persistent compilation cache (diffsim/_cli/_cache.py)

# Exit codes: 0 gains found that meet every constraint; 2 bad input; 3 infeasible (no gains
# found that meet every constraint: one line names the worst one).
INFEASIBLE = 3

STRUCTURES = ("pd", "friction_feedforward", "admittance")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", metavar="MODEL.json")
    parser.add_argument("--rate", type=float, help="controller rate [Hz] (default: the model's)")
    parser.add_argument("--task", required=True, choices=("track", "impedance", "walking"))
    parser.add_argument("-o", "--output", required=True, metavar="GAINS.json")
    parser.add_argument("--force", action="store_true", help="replace an existing output")
    parser.add_argument(
        "--reference", metavar="REC.mcap", help="track its reference (or position) channel"
    )
    parser.add_argument("--trial", help="which trial of --reference (default: the first)")
    parser.add_argument("--posterior", metavar="SAMPLES.npz", help="parameter samples: robust")
    parser.add_argument(
        "--margin",
        type=float,
        help="passivity margin delta [N m s/rad] (default: 10 %% of the damping)",
    )
    parser.add_argument(
        "--controller", choices=STRUCTURES, help="structure (default: the model's, else pd)"
    )
    parser.add_argument("--target-stiffness", type=float, help="impedance k* [N m/rad]")
    parser.add_argument("--target-damping", type=float, help="impedance c* [N m s/rad]")
    parser.add_argument("--torque-limit", type=float, help="largest |command| [N m]")
    parser.add_argument("--velocity-limit", type=float, help="largest |velocity| [rad/s]")
    parser.add_argument(
        "--human-stiffness",
        type=floats,
        default=[100.0, 1000.0, 10000.0],
        metavar="K1,K2,...",
        help="stiffnesses [N m/rad] of the person (or environment) coupled to the joint: the "
        "tuned gains must keep the coupled loop stable against each (default 100,1000,10000)",
    )
    parser.add_argument(
        "--human-damping",
        type=float,
        default=0.0,
        help="damping [N m s/rad] of the person coupled to the leg (--task walking only)",
    )
    parser.add_argument(
        "--min-phase-margin",
        type=float,
        metavar="DEG",
        help="required phase margin against each human stiffness [deg] (default 30; track "
        "and impedance)",
    )
    parser.add_argument(
        "--min-gain-margin",
        type=float,
        metavar="DB",
        help="required gain margin against each human stiffness [dB] (default 6; track and "
        "impedance)",
    )
    parser.add_argument(
        "--allow-infeasible",
        action="store_true",
        help="write GAINS.json even when no gains meet every constraint (exit 3 all the same)",
    )
    walking = parser.add_argument_group("--task walking (the knee-ankle leg; MODEL.json: the knee)")
    walking.add_argument("--speed", type=float, default=1.1, help="walking speed [m/s]")
    walking.add_argument("--subject", default="able-bodied", choices=("able-bodied", "amputee"))
    walking.add_argument("--strides", type=float, default=1.0, help="strides in the objective")
    walking.add_argument("--settle", type=float, default=0.0, help="strides walked before it")
    parser.add_argument("--duration", type=float, default=2.0, help="default trial length [s]")
    parser.add_argument("--amplitude", type=float, help="chirp amplitude [rad] or [N m]")
    parser.add_argument("--maxiter", type=int, default=60, help="optimiser iterations")
    parser.add_argument("--substeps", type=int, default=5, help="plant substeps per tick")
    parser.add_argument(
        "--optimise-samples",
        type=int,
        default=128,
        metavar="N",
        help="with --posterior, optimise over at most N of its samples (the lowest-damping "
        "ones, the inertia extremes, a stratification of the rest; 0: all); the shares and "
        "performance printed are verified over all of them (default %(default)d)",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=10,
        metavar="N",
        help="write the optimiser's state to GAINS.tune-checkpoint.npz every N iterations",
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue from GAINS.tune-checkpoint.npz"
    )
    parser.add_argument(
        "--keep-checkpoint",
        action="store_true",
        help="keep GAINS.tune-checkpoint.npz after a finished run (to --resume it to a larger "
        "--maxiter); by default it is removed once GAINS.json is written",
    )


def run(args: argparse.Namespace) -> int:
    import math

    import jax

    jax.config.update("jax_enable_x64", True)
    if args.task == "walking":
        from .walking import run_walking

        return run_walking(args)
    from diffsim._errors import InputError
    from diffsim._files import check_writable
    from diffsim.documents.model import load_model

    check_writable(args.output, force=args.force)
    model = load_model(args.model)
    from diffsim._cli._rate import controller_rate

    args.min_gain_margin = 6.0 if args.min_gain_margin is None else args.min_gain_margin
    args.min_phase_margin = 30.0 if args.min_phase_margin is None else args.min_phase_margin

    rate = controller_rate(model, args.rate, args.model)
    for name in ("margin", "target_stiffness", "target_damping", "amplitude", "min_gain_margin"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise InputError(f"--{name.replace('_', '-')} {value} must be a finite number >= 0")
    if (
        not (math.isfinite(args.duration) and args.duration > 0)
        or args.maxiter < 1
        or args.substeps < 1
    ):
        raise InputError("--duration, --maxiter and --substeps must be positive")
    if args.optimise_samples < 0:
        raise InputError(f"--optimise-samples {args.optimise_samples} must be >= 0 (0: all)")
    if args.human_damping != 0:  # the single-joint requirement couples a pure spring
        raise InputError(
            f"--human-damping {args.human_damping}: only --task walking couples a damped "
            "person; track and impedance check stability against --human-stiffness alone"
        )
    checkpoint = checkpoint_file(args)
    if args.duration * rate < 2:
        raise InputError(f"--duration {args.duration} s is fewer than 2 samples at {rate:g} Hz")
    for name in ("torque_limit", "velocity_limit"):
        value = getattr(args, name)
        if value is not None and not value > 0:
            raise InputError(f"--{name.replace('_', '-')} {value} must be > 0")
    if not 0 <= args.min_phase_margin < 180:
        raise InputError(f"--min-phase-margin {args.min_phase_margin} must be in [0, 180) deg")

    import tune
    from diffsim._bounds import check_size
    from diffsim.documents.posterior import load_posterior

    if not args.reference:
        check_size(args.duration * rate, args.substeps, what="--duration x --rate, --substeps")
    joint = model.joint
    structure, baseline = _structure(args, model)
    task = _task(args, joint, rate)
    samples = names = None
    if args.posterior:
        samples, names = load_posterior(args.posterior, model.document.get("parameters", {}))
        check_size(
            task.inputs.reference.shape[-1],
            args.substeps,
            len(samples),
            what="--duration x --rate, --substeps, samples of --posterior",
        )
    constraints = tune.Constraints(
        margin=args.margin,
        stability=tune.StabilityRequirement(
            human_stiffness=tuple(args.human_stiffness),
            min_gain_margin_db=args.min_gain_margin,
            min_phase_margin_deg=args.min_phase_margin,
        ),
    )
    solver = solver_of(args, checkpoint, samples=args.optimise_samples or None)
    from rich.console import Console

    from diffsim._cli._progress import tune_bar

    console = Console(stderr=True)
    with tune_bar(console, args.maxiter, console.is_terminal) as bar:
        result = tune.tune(
            joint,
            task,
            structure=structure,
            baseline=baseline,
            samples=samples,
            names=names,
            constraints=constraints,
            solver=solver,
            progress=_progress(bar, console),
        )
    try:
        _check_finite(result, joint)
    except Exception:
        # A diverged run's advice is another command (more substeps, a smaller amplitude),
        # which could not resume this checkpoint: a fresh run leaves no file behind.
        if not args.resume:
            checkpoint.unlink(missing_ok=True)
        raise
    document = tune.gains_document(
        result,
        extra={
            "model": str(args.model),
            "posterior": args.posterior,
            "reference": args.reference,
            "baseline_source": "default" if baseline is None else "model",
            "targets": {"stiffness": task.target_stiffness, "damping": task.target_damping}
            if task.kind == "impedance"
            else None,
        },
    )
    _print(result)
    code = finish(args, result, document, checkpoint)
    if code == 0:
        from diffsim._cli._text import printable

        print(printable(f"tuned {result.structure} gains for task {result.task} -> {args.output}"))
    return code


def finish(args, result, document: dict, checkpoint) -> int:
    """GAINS.json written (an infeasible result only with --allow-infeasible, exit 3 either
    way) and the checkpoint dropped unless kept: every task ends here."""
    from diffsim._files import write_json

    feasible = result.status == "feasible"
    if feasible or args.allow_infeasible:
        write_json(args.output, document, force=args.force)
    if not args.keep_checkpoint:  # only now: GAINS.json holds what it held
        checkpoint.unlink(missing_ok=True)
    if feasible:
        return 0
    name, margin = result.binding
    written = (
        f"written to {args.output} (--allow-infeasible)"
        if args.allow_infeasible
        else ("nothing written (--allow-infeasible writes them)")
    )
    unit = _unit(result, name)
    print(
        f"diffsim tune: infeasible: no gains found meet every constraint; the smallest "
        f"violation found: {name} misses by {-margin:.4g}{f' ({unit})' if unit else ''}; "
        f"{written}",
        file=sys.stderr,
    )
    return INFEASIBLE


def solver_of(args, checkpoint, samples: int | None = None):
    """`tune.Solver` from the flags every task shares (iterations, checkpoint, resume)."""
    import tune

    return tune.Solver(
        maxiter=args.maxiter,
        checkpoint=checkpoint,
        checkpoint_every=args.checkpoint_every,
        resume=args.resume,
        samples=samples,
    )


def checkpoint_file(args):
    """GAINS.tune-checkpoint.npz beside the output: there to --resume, absent otherwise."""
    from diffsim._errors import InputError
    from tune._checkpoint import checkpoint_path

    checkpoint = checkpoint_path(args.output)
    if args.checkpoint_every < 1:
        raise InputError(f"--checkpoint-every {args.checkpoint_every} must be at least 1")
    if args.resume and not checkpoint.exists():
        raise InputError("--resume: no checkpoint to continue", path=checkpoint)
    if not args.resume and not args.force and checkpoint.exists():
        raise InputError(
            "exists: the state of an earlier tuning; pass --resume to continue it or --force "
            "to start anew (replacing it)",
            path=checkpoint,
        )
    return checkpoint


def _progress(bar, console):
    """The library's per-iteration report: a bar on a terminal (iteration, objective, largest
    constraint violation), else only its notes (checkpoints) as lines."""

    def show(p) -> None:
        if bar is None:
            if p.note:
                print(p.note)
            return
        if p.note:
            console.log(p.note)
        state = "holds" if p.violation <= 0 else f"{p.violation:.3g}"
        bar(p.iteration, f"objective {p.objective:.4g}  violation {state}")

    return show


def _unit(result, name) -> str:
    entry = result.constraints.get(name.split(" ")[0], {})
    if name.endswith("(share of samples)"):
        return "share of samples"
    return entry.get("unit") or (
        "N m" if name == "torque_limit" else "rad/s" if name == "velocity_limit" else ""
    )


def _check_finite(result, joint) -> None:
    """A simulation that diverged while tuning leaves NaN gains: say so, write nothing."""
    import math

    from diffsim._errors import SimulationError
    from diffsim.documents.model import joint_parameters

    values = {**result.gains, "objective": result.performance.get("objective", math.nan)}
    bad = [f"{n}={v:g}" for n, v in values.items() if not math.isfinite(v)]
    if bad:
        params = ", ".join(f"{n}={v:g}" for n, v in joint_parameters(joint).items())
        raise SimulationError(
            f"tuning diverged ({', '.join(bad)}) with {params}; try more --substeps or a "
            "smaller --amplitude"
        )


def _structure(args, model):
    """The structure to tune and the model's gains as the baseline when they match."""
    from tune import controller_gains

    gains, structure = None, None
    if model.controller is not None:
        try:
            structure, gains = controller_gains(model.controller)
        except ValueError:
            pass
    wanted = args.controller or structure or "pd"
    return wanted, gains if wanted == structure else None


def _task(args, joint, rate):
    import math

    import tune

    limits = {
        "torque_limit": args.torque_limit
        if args.torque_limit is not None
        else float(joint.drive.torque_limit),
        "velocity_limit": math.inf if args.velocity_limit is None else args.velocity_limit,
        "substeps": args.substeps,
    }
    if args.task == "track":
        if args.reference:
            inputs = _reference(args.reference, args.trial, rate)
        else:
            amplitude = 0.3 if args.amplitude is None else args.amplitude
            inputs = tune.default_reference(rate, duration=args.duration, amplitude=amplitude)
        return tune.Task(inputs, "track", **limits)
    k_default, c_default = tune.default_targets(joint, 1.0 / rate)
    k_star = args.target_stiffness or k_default
    c_star = args.target_damping or c_default
    if not (k_star > 0 and c_star > 0):
        from diffsim._errors import InputError

        raise InputError("--target-stiffness and --target-damping must be > 0")
    amplitude = 0.1 * k_star if args.amplitude is None else args.amplitude
    inputs = tune.impedance_chirp(rate, amplitude, duration=args.duration)
    return tune.Task(inputs, "impedance", k_star, c_star, **limits)


def _reference(path, trial_name, rate):
    """The reference (else position) channel of a recorded trial, resampled to `rate`."""
    import numpy as np

    from diffsim._bounds import check_size
    from diffsim._errors import InputError
    from diffsim._mcap import read_recording
    from diffsim._simulate import trial_inputs

    recording = read_recording(path)
    trials = [t for t in recording.trials if trial_name in (None, t.name)]
    if not trials:
        raise InputError(f"no trial named {trial_name!r}", path=path)
    trial = trials[0]
    role = next((r for r in ("reference", "position") if r in trial.channels), None)
    if role is None:
        raise InputError(
            f"trial {trial.name!r} has no 'reference' or 'position' channel", path=path
        )
    values = np.asarray(trial[role], dtype=float)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"trial {trial.name!r}, channel {role!r}, sample {k}: {values[k]}", path=path
        )
    time = np.asarray(trial.time, dtype=float)
    check_size((time[-1] - time[0]) * rate, what=f"{path}: trial {trial.name!r} at {rate:g} Hz")
    grid = time[0] + np.arange(int(np.floor((time[-1] - time[0]) * rate)) + 1) / rate
    if grid.size < 2:
        raise InputError(f"trial {trial.name!r} is too short to track", path=path)
    reference = np.interp(grid, time, values)
    return trial_inputs(1.0 / rate, reference=reference, initial_position=float(reference[0]))


def _print(result) -> None:
    """Gains, margins, the objective against the baseline, and the convergence record."""
    p, q, o = result.performance, result.baseline_performance, result.optimiser
    mean = "mean_objective" if "mean_objective" in p else "objective"
    print(f"{result.structure} gains for task {result.task}:")
    for name, value in result.gains.items():
        print(f"  {name:22s} {value:12.6g}   (baseline {result.baseline[name]:.6g})")
    print(
        f"objective ({result.objective_name}): {p[mean]:.6g}, baseline {q[mean]:.6g}"
        + (
            f"; rmse {p['rmse']:.6g} (baseline {q['rmse']:.6g})"
            if result.task == "impedance"
            else ""
        )
    )
    active = {n: v for n, v in o["multipliers"].items() if v > 0}
    print(
        "penalty terms (multipliers of active constraints, separate from the objective): "
        + (", ".join(f"{n} {v:.3g}" for n, v in active.items()) if active else "none")
    )
    for name, c in result.constraints.items():
        extra = ""
        if name.startswith("stability_kh_"):
            gm, pm = c["gain_margin_db"], c["phase_margin_deg"]
            extra = (
                f"  (|z|max {c['spectral_radius']:.6f}, gain margin "
                f"{'inf' if gm is None else f'{gm:.3g} dB'}, phase margin "
                f"{'n/a' if pm is None else f'{pm:.3g} deg'})"
            )
        print(
            f"  {name:22s} margin {c['margin']:10.4g} {c.get('unit', ''):10s} "
            f"{'ok' if c['ok'] else 'VIOLATED'}{extra}"
        )
    if result.robust:
        r = result.robust
        print(
            f"robust: {r['samples']} samples, all constraints hold for {100 * r['fraction_all']:.2f} %"
            + _optimised_over(r)
        )
    print(
        f"convergence: {'converged' if o['converged'] else 'NOT converged'} after "
        f"{o['iterations']} iterations ({o['stop']}); projected-gradient residual "
        f"{o['residual']:.3g} (tol {o['tol']:g}, relative), complementarity "
        f"{o['complementarity']:.3g}, largest constraint violation {o['max_violation']:.3g}"
    )
    for warning in result.warnings:
        print(f"diffsim tune: warning: {warning}", file=sys.stderr)


def _optimised_over(robust) -> str:
    o = robust.get("optimised_over")
    if o is None or o["samples"] == o["of"]:
        return ""
    return f" (verified over all; the optimiser worked on {o['samples']} of them)"
