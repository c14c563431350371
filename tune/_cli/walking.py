"""`diffsim tune --task walking`: the leg's finite-state controller gains (`tune.WalkingTask`),
parsed by `diffsim tune`'s own arguments and ended by its `finish` (exit 3 on a missed
constraint, like every task)."""

from __future__ import annotations

import argparse
import sys

from .tune import checkpoint_file, finish, solver_of


def run_walking(args: argparse.Namespace) -> int:
    """`--task walking`: the leg's finite-state controller gains (`tune.WalkingTask`)."""
    import math

    from diffsim._cli._rate import controller_rate
    from diffsim._errors import InputError
    from diffsim._files import check_writable
    from diffsim.documents.model import load_model

    check_writable(args.output, force=args.force)
    model = load_model(args.model)
    rate = 1000.0 if args.rate is None and model.sample_rate is None else None
    rate = rate or controller_rate(model, args.rate, args.model)
    if args.margin is not None and not (math.isfinite(args.margin) and args.margin >= 0):
        raise InputError(f"--margin {args.margin} must be a finite number >= 0")
    if not (math.isfinite(args.strides) and args.strides > 0) or args.maxiter < 1:
        raise InputError("--strides and --maxiter must be positive")
    if not (math.isfinite(args.settle) and args.settle >= 0):
        raise InputError(f"--settle {args.settle} must be a finite number >= 0")
    if not (math.isfinite(args.human_damping) and args.human_damping >= 0):
        raise InputError(f"--human-damping {args.human_damping} must be a finite number >= 0")
    if args.posterior:
        raise InputError("--posterior is not supported with --task walking")
    for flag, value in (("--min-gain-margin", args.min_gain_margin),
                        ("--min-phase-margin", args.min_phase_margin)):  # fmt: skip
        if value is not None:  # the leg's requirement is coupled stability alone
            raise InputError(
                f"{flag} {value}: --task walking checks the stability of the leg coupled to "
                "--human-stiffness and --human-damping, not gain or phase margins"
            )
    checkpoint = checkpoint_file(args)
    from rich.console import Console

    import tune
    from diffsim._cli._progress import tune_bar
    from tune._walking import leg_joints

    joints = leg_joints(model, args.model)
    task = tune.WalkingTask(
        speed=args.speed,
        subject=args.subject,
        strides=args.strides,
        settle=args.settle,
        sample_period=1.0 / rate,
    )
    constraints = tune.Constraints(
        margin=args.margin,
        stability=tune.StabilityRequirement(human_stiffness=tuple(args.human_stiffness)),
        human_damping=args.human_damping,
    )
    solver = solver_of(args, checkpoint)
    console = Console(stderr=True)
    with tune_bar(console, args.maxiter, console.is_terminal) as bar:
        result = tune.tune(
            joints,
            task,
            constraints=constraints,
            solver=solver,
            progress=_walking_progress(bar, console),
        )
    if not math.isfinite(result.performance["objective"]):
        from diffsim._errors import SimulationError

        if not args.resume:  # nothing a resume could use
            checkpoint.unlink(missing_ok=True)
        raise SimulationError("walking diverged for every gain tried; nothing written")
    document = tune.gains_document(result, extra={"model": str(args.model)})
    writes = result.status == "feasible" or args.allow_infeasible
    _print_walking(result, args.output if writes else None)
    return finish(args, result, document, checkpoint)


def _walking_progress(bar, console):
    """Per iteration the pooled RMS angle error [deg] (a bar on a terminal, else a line);
    checkpoint notes as lines."""
    import math

    def show(p) -> None:
        if p.note and bar is not None:
            console.log(p.note)
        elif p.note:
            print(p.note)
        if bar is None:
            print(f"  iteration {p.iteration:3d}: rms error {math.degrees(p.objective):.4f} deg")
        else:
            bar(p.iteration, f"rms error {math.degrees(p.objective):.4f} deg")

    return show


def _print_walking(result, output) -> None:
    from diffsim._cli._text import printable

    w = result.walking
    written = output is not None
    print(printable(f"tuned walking gains at {w.speed:g} m/s" + (f" -> {output}" * written)))
    table = "table IV/V, adapted" if w.adaptation else "table IV/V"
    for label, p in (
        (table, result.baseline_performance),
        ("passive start", w.start_performance),
        ("tuned", result.performance),
    ):
        print(
            f"  {label:19s} rms knee {p['rms_knee_deg']:.3f} deg, ankle {p['rms_ankle_deg']:.3f} deg"
        )
    worst = min(result.constraints.items(), key=lambda item: item[1]["margin"])
    ok = all(c["ok"] for c in result.constraints.values())
    print(
        f"  {len(result.constraints)} constraints {'all met' if ok else 'VIOLATED'}; "
        f"smallest margin {worst[0]} {worst[1]['margin']:.4g}"
    )
    o = result.optimiser
    print(
        f"  convergence: {'converged' if o['converged'] else 'NOT converged'} after "
        f"{o['iterations']} iterations ({o['stop']}); gradient-mapping error "
        f"{o['gradient_mapping_error']:.3g} (tol {o['tol']:g}), {o['rejected_steps']} steps "
        "refused"
    )
    for warning in result.warnings:
        print(f"diffsim tune: warning: {warning}", file=sys.stderr)
