"""`diffsim identify`: fit one joint's parameters to recorded trials -> MODEL.json."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

HELP = "identify a joint's inertia, friction and gravity terms from recordings (.mcap)"
COMPILES = True  # runs JAX programs: the persistent compilation cache (diffsim/_cli/_cache.py)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recordings", nargs="+", metavar="REC.mcap", help="recordings to fit")
    parser.add_argument(
        "--trial", action="append", metavar="NAME", help="fit only these trials (repeatable)"
    )
    parser.add_argument(
        "--friction",
        required=True,
        choices=("viscous", "coulomb", "stribeck", "lugre", "auto"),
        help="friction model; auto fits all four and chooses by BIC",
    )
    parser.add_argument(
        "--fix", action="append", metavar="NAME=VALUE", help="hold a parameter (SI units)"
    )
    parser.add_argument(
        "--bounds", action="append", metavar="NAME=LO:HI", help="keep a parameter inside"
    )
    parser.add_argument(
        "--start",
        action="append",
        metavar="NAME=VALUE",
        help="start the fit of a parameter here (SI units; repeatable), not at its "
        "equation-error estimate",
    )
    parser.add_argument(
        "--multistart",
        type=int,
        default=0,
        metavar="N",
        help="also solve from N starts around the start at once (scrambled Sobol, magnitudes "
        "within 4x) and keep the lowest cost; for far or doubtful starts",
    )
    parser.add_argument(
        "--substeps",
        type=int,
        default=10,
        metavar="N",
        help="plant substeps per sample in the fit's simulations (default 10); more if a "
        "warning says the step is too coarse",
    )
    parser.add_argument(
        "--validate", action="append", default=[], metavar="REC.mcap", help="held-out recordings"
    )
    parser.add_argument(
        "--window",
        metavar="START:END",
        help="fit only these seconds of each trial (either side optional, e.g. 0.72:)",
    )
    parser.add_argument(
        "--joint",
        choices=("knee", "ankle"),
        default="knee",
        help="the leg joint a walking recording's swings identify (default knee); in "
        "`import`, --joint is the joint's type (rotary, prismatic) instead",
    )
    parser.add_argument(
        "--bootstrap",
        type=int,
        default=0,
        metavar="B",
        help="intervals from a residual (moving-block) bootstrap of B refits instead of the "
        "HAC covariance (honest for stick-slip fits; B of 100+ for the 95 %% quantiles); "
        "--seed seeds it",
    )
    parser.add_argument(
        "--delay",
        action="store_true",
        help="fit an input delay per open-loop trial with a torque channel (the torque acts "
        "that long after its time stamp, within 64 samples); reported per trial",
    )
    parser.add_argument(
        "--bootstrap-block",
        type=float,
        metavar="SECONDS",
        help="the bootstrap's block length (default: each trial's HAC bandwidth)",
    )
    parser.add_argument("-o", "--output", required=True, metavar="MODEL.json")
    parser.add_argument("--force", action="store_true", help="replace MODEL.json if it exists")
    mcmc = parser.add_argument_group("posterior by MCMC (emcee, from the least-squares optimum)")
    mcmc.add_argument(
        "--mcmc", action="store_true", help="sample the posterior; samples to MODEL.posterior.npz"
    )
    mcmc.add_argument(
        "--walkers", type=int, metavar="N", help="ensemble size (default 2 max(16, dims + 1))"
    )
    mcmc.add_argument(
        "--steps",
        default="2000",
        metavar="N",
        help="chain length, or 'auto': until 50 autocorrelation times",
    )
    mcmc.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="S",
        help="walkers' start and moves, and the bootstrap's resampling",
    )
    mcmc.add_argument(
        "--priors", metavar="PRIORS.toml", help="override the default priors and the likelihood"
    )
    mcmc.add_argument(
        "--resume", action="store_true", help="continue the chain of MODEL.mcmc-checkpoint.npz"
    )
    mcmc.add_argument(
        "--keep-checkpoint",
        action="store_true",
        help="keep MODEL.mcmc-checkpoint.npz after a finished run (to --resume it to more "
        "--steps); by default it is removed once MODEL.json is written",
    )


def _trials(paths, names, joint):
    """The trials of the recordings at `paths` (those called `names`, if given), walking trials
    expanded to `joint`'s swings, each checked now and named by its file (not after a fit)."""
    from diffsim._errors import InputError
    from diffsim._mcap import read_recording
    from identify._data import trial_data
    from identify._walking import expand

    for path in paths:
        _check_not_a_log(path)
    recorded = [(path, t) for path in paths for t in read_recording(path).trials]
    if names:
        known = {t.name for _, t in recorded}
        missing = [n for n in names if n not in known]
        if missing:
            raise InputError(f"--trial {missing[0]!r}: no such trial (have: {sorted(known)})")
        recorded = [(path, t) for path, t in recorded if t.name in names]
    trials = []
    for path, trial in recorded:
        # Walking trials -> the chosen leg joint's swings as one-joint trials (identify/_walking).
        for one in expand([trial], joint, source=str(path)):
            trial_data(one, source=str(path))
            trials.append(one)
    return trials


# Logs `diffsim import` reads; identify reads only the recordings it writes.
_LOG_SUFFIXES = (".csv", ".tsv", ".txt", ".mat")


def _check_not_a_log(path) -> None:
    from diffsim._errors import InputError

    suffix = Path(path).suffix.lower()
    if suffix in _LOG_SUFFIXES:
        raise InputError(
            f"a {suffix} log, not a recording (.mcap): convert it first, e.g. "
            f"`diffsim import {path} -o {Path(path).stem}.mcap --kind KIND --channel ROLE=COLUMN`",
            path=path,
        )


def single_threaded_blas() -> bool:
    """Run the OpenBLAS of numpy and scipy (their wheels' own copies) on one thread, unless
    OPENBLAS_NUM_THREADS says how many; returns whether it did.

    identify's dense algebra is small (pinv, lstsq and SVDs of some 100 x 100), where
    OpenBLAS's threads only contend with XLA's: on the shared 2-core CPU a 112 x 112 pinv took
    2 to 320 ms threaded, 2 ms on one thread, and the covariances of a Stribeck fit 1.1 s
    against 0.3 s. The variable is read when numpy loads, before this runs, so the thread
    count is set through the library's own call.
    """
    if "OPENBLAS_NUM_THREADS" in os.environ:
        return False
    import ctypes

    import numpy

    done = False
    for folder in ("numpy.libs", "scipy.libs"):
        for path in (Path(numpy.__file__).parent.parent / folder).glob("libscipy_openblas*.so*"):
            try:
                library = ctypes.CDLL(str(path))  # the loaded copy: same handle
            except OSError:
                continue
            for name in ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads"):
                if hasattr(library, name):
                    getattr(library, name)(1)
                    done = True
                    break
    return done


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    single_threaded_blas()

    from rich.console import Console

    from diffsim._cli._parse import parse_assignments, parse_bounds, parse_steps, parse_window
    from diffsim._cli._rate import check_seed
    from diffsim._cli._text import markup, printable
    from diffsim._files import check_writable, output_set, write_json
    from identify import FitOptions, SamplerOptions, identify, result_document
    from identify._data import check_window
    from identify._parameters import check_physical

    check_writable(args.output, force=args.force)  # before any work
    check_seed(args.seed)
    request = None
    if args.mcmc or args.resume:
        from identify.bayes._request import mcmc_request

        sampler = SamplerOptions(
            walkers=args.walkers, steps=parse_steps(args.steps), seed=args.seed
        )
        request = mcmc_request(
            args.output,
            options=sampler,
            priors=args.priors,
            resume=args.resume,
            force=args.force,
        )
    fix = parse_assignments(args.fix, "fix")
    bounds = parse_bounds(args.bounds)
    start = parse_assignments(args.start, "start")
    check_physical(fix, bounds)  # before reading any recording
    options = FitOptions(substeps=args.substeps, multistart=args.multistart)
    window = parse_window(args.window)
    if window is not None:
        check_window(*window)
    trials = _trials(args.recordings, args.trial, args.joint)
    validate = _trials(args.validate, None, args.joint)
    console = Console(stderr=True)
    with console.status("identifying") as status:
        result = identify(
            trials,
            friction=args.friction,
            fix=fix,
            bounds=bounds,
            start=start,
            validate=validate,
            window=window,
            delay=args.delay,
            options=options,
            bootstrap=args.bootstrap,
            bootstrap_block=args.bootstrap_block,
            seed=args.seed,
            progress=lambda stage: status.update(markup(stage)),
        )
    document = result_document(result)
    with output_set():  # the samples, then MODEL.json: renamed together once both are written
        if request is not None:
            from diffsim._cli._progress import chain_bar
            from identify.bayes._request import sample_for_model

            try:
                with chain_bar(console, console.is_terminal) as progress:
                    document, posterior = sample_for_model(
                        result, document, request, progress=progress, say=_log
                    )
            except KeyboardInterrupt as e:
                if e.args:  # the chain was saved: say how to go on, in the one line main prints
                    raise type(e)(f"{e}; the same command with --resume continues") from None
                raise
            for warning in document["mcmc"]["warnings"]:
                print(f"diffsim identify: warning: MCMC: {printable(warning)}", file=sys.stderr)
        write_json(args.output, document, force=args.force)
    if request is not None and not args.keep_checkpoint:
        # Only now: MODEL.json and the samples are written, so the chain is not lost.
        request.checkpoint.unlink(missing_ok=True)
    out = Console()
    _summary(out, result, args.output)
    if request is not None:
        _posterior_summary(out, document)
    for warning in result.warnings:
        print(f"diffsim identify: warning: {printable(warning)}", file=sys.stderr)
    # Last: the optimiser's status and the model's adequacy, never "converged" alone.
    out.print(
        markup(f"{result.status} ({result.wall_time:.1f} s)"), highlight=False, soft_wrap=True
    )
    return 0


def _summary(console, result, output) -> None:
    from rich.table import Table

    from diffsim._cli._text import markup
    from diffsim._units import parameter_unit

    fit = result.chosen
    ratio = result.per_unit_inertia
    captions = []
    if ratio:
        captions.append(
            "per unit inertia: no trial applies a torque, so the inertia is fixed to 1 and "
            "every torque term is its ratio to the inertia"
        )
    if fit.bootstrap:
        captions.append(f"std: a moving-block residual bootstrap of {_replicates(fit)} refits")
    table = Table(
        title=markup(f"{result.joint} joint, {fit.friction} friction -> {output}"),
        caption="; ".join(captions) or None,
    )
    spread = "std (bootstrap)" if fit.bootstrap else "std"
    for column in ("parameter", "value", spread, "unit"):
        table.add_column(column, justify="left" if column in ("parameter", "unit") else "right")
    for name, value in fit.values.items():
        std = "fixed" if name in fit.fixed else f"{fit.std[name]:.3g}"
        table.add_row(name, f"{value:.6g}", std, parameter_unit(name, result.joint, ratio))
    console.print(table)
    rows = [(t, "") for t in fit.trials] + [(t, " (validation)") for t in result.validation]
    delays = any("delay" in t for t, _ in rows)
    trials = Table(
        title="fit per trial (position): segments, and a free run of the whole trial",
        caption="Ljung-Box p: the chance of residuals this autocorrelated were they white "
        "noise; near 0, they hold structure the model does not explain, and the intervals "
        "allow for it (HAC or bootstrap)",
    )
    columns = ("trial", "RMSE", "fit %", "RMSE/noise", "Ljung-Box p", "free-run RMSE",
               "free-run fit %", "substep sens.") + (("input delay [ms]",) if delays else ())  # fmt: skip
    for column in columns:
        trials.add_column(column, justify="right", no_wrap=column == "trial")
    for t, tag in rows:
        m, run = t["metrics"], t.get("free_run", {})
        diverged = "diverged_at" in run
        p = m["ljung_box"]["p_value"]
        delay = (f"{1e3 * t['delay']:.3g}" if "delay" in t else "-",) if delays else ()
        trials.add_row(
            markup(t["name"]) + tag,
            f"{m['rmse']:.3g}",
            f"{m['fit_percent']:.4g}",
            f"{m['rmse'] / m['noise_std']:.3g}" if m["noise_std"] > 0 else "-",
            "< 1e-15" if p < 1e-15 else f"{p:.2g}",
            "diverged" if diverged else f"{run.get('rmse', float('nan')):.3g}",
            "-" if diverged else f"{run.get('fit_percent', float('nan')):.4g}",
            f"{t['substep_sensitivity']:.2g}",
            *delay,
        )
    console.print(trials)
    if len(result.fits) > 1:
        criteria = Table(title="model selection")
        for column in ("friction", "AIC", "BIC"):
            criteria.add_column(column, justify="right")
        for name, f in result.fits.items():
            mark = " *" if name == fit.friction else ""
            criteria.add_row(name + mark, f"{f.criteria['aic']:.1f}", f"{f.criteria['bic']:.1f}")
        console.print(criteria)


def _replicates(fit) -> int | str:
    return fit.uncertainty.get("bootstrap", {}).get("replicates", "?")


def _log(message: str) -> None:
    """A line on stderr, unwrapped (rich wraps at 80 columns off a terminal)."""
    print(message, file=sys.stderr, flush=True)


def _posterior_summary(console, document) -> None:
    """The posterior beside the least-squares table: the same parameters, mean, std and the
    90 % interval, with each one's autocorrelation time and effective sample size."""
    from rich.table import Table

    from diffsim._units import parameter_unit

    mcmc = document["mcmc"]
    table = Table(
        title=f"posterior (MCMC: {mcmc['walkers']} walkers x {mcmc['steps']} steps, "
        f"{mcmc['samples']} samples after burn-in {mcmc['burn_in']}, thinning {mcmc['thin']})"
    )
    for column in ("parameter", "mean", "std", "5 %", "95 %", "tau [steps]", "ESS", "unit"):
        table.add_column(column, justify="left" if column in ("parameter", "unit") else "right")
    tau, ess = mcmc["autocorrelation_time"], mcmc["effective_sample_size"]
    for name, entry in document["parameters"].items():
        p = entry.get("posterior")
        if p is None:
            continue
        table.add_row(
            name,
            f"{p['mean']:.6g}",
            f"{p['std']:.3g}",
            f"{p['q05']:.6g}",
            f"{p['q95']:.6g}",
            f"{tau[name]:.1f}" if name in tau else "",
            f"{ess[name]:.0f}" if name in ess else "",
            parameter_unit(name, document["joint"]),
        )
    console.print(table)
    console.print(
        f"acceptance {mcmc['acceptance_fraction']:.2f}; the chain spans "
        f"{mcmc['steps_per_autocorrelation_time']:.0f} autocorrelation times (of the slowest "
        f"coordinate; 50 are needed for reliable estimates); "
        + ("converged" if mcmc["converged"] else "NOT converged: see the warnings")
    )
