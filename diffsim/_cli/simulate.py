"""`diffsim simulate`: a synthetic recording from a model file, or a replay of a recording."""

from __future__ import annotations

import argparse

HELP = "simulate trials from a model file (synthetic data) or replay a recorded trial"
COMPILES = True  # runs JAX programs: the persistent compilation cache (diffsim/_cli/_cache.py)

TRIALS = ("chirp", "free_swing", "step", "sine", "walking")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", metavar="MODEL.json", help="parameters (and controller)")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--trial", action="append", choices=TRIALS, help="trial kind; repeat for several"
    )
    what.add_argument("--replay", metavar="REC.mcap", help="re-simulate a recorded trial")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.mcap")
    parser.add_argument("--force", action="store_true", help="replace an existing output")
    g = parser.add_argument_group("synthetic trials")
    g.add_argument("--duration", type=float, help="[s]")
    g.add_argument("--rate", type=float, help="controller rate [Hz] (default: model's, 1000)")
    g.add_argument("--amplitude", type=float, help="torque [N m] or reference [rad]")
    g.add_argument("--bias", type=float, help="torque chirp bias [N m]")
    g.add_argument("--f0", type=float, help="chirp start frequency [Hz]")
    g.add_argument("--f1", type=float, help="chirp end frequency [Hz]")
    g.add_argument("--frequency", type=float, help="sine frequency [Hz]")
    g.add_argument("--initial-position", type=float, help="[rad or m]")
    g.add_argument("--initial-velocity", type=float, help="[rad/s or m/s]")
    g.add_argument("--counts", type=int, help="encoder counts per revolution (quantisation)")
    g.add_argument("--noise", type=float, help="position noise std [rad or m]")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--substeps", type=int, default=10, help="plant substeps per tick")
    g.add_argument("--speed", type=float, default=1.1, help="walking speed [m/s]")
    g.add_argument("--strides", type=int, default=1, help="walking strides")


MAX_SAMPLES = 10**8  # ticks of one synthetic trial: beyond it the trajectory will not fit


def _check_options(args) -> None:
    """Refuse non-finite, non-positive or absurd numbers before any work (InputError)."""
    import math

    from .._errors import InputError
    from .._units import MAX_SAMPLE_RATE

    def bad(name, value, why):
        raise InputError(f"--{name.replace('_', '-')} {value} {why}")

    for name in ("amplitude", "bias", "initial_position", "initial_velocity", "speed"):
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            bad(name, value, "is not finite")
    for name in ("duration", "frequency", "speed"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            bad(name, value, "must be a finite number > 0")
    for name in ("f0", "f1", "noise"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value >= 0):
            bad(name, value, "must be a finite number >= 0")
    if args.rate is not None and not (
        math.isfinite(args.rate) and 0 < args.rate <= MAX_SAMPLE_RATE
    ):
        bad("rate", args.rate, f"must be a number of Hz > 0 and at most {MAX_SAMPLE_RATE:g}")
    if args.duration is not None and not 2 <= args.duration * (args.rate or 1000.0) <= MAX_SAMPLES:
        bad("duration", args.duration, f"gives fewer than 2 or more than {MAX_SAMPLES:g} samples")
    for name in ("substeps", "strides"):
        if getattr(args, name) < 1:
            bad(name, getattr(args, name), "must be 1 or more")
    from .._bounds import check_size

    samples = (args.duration or 10.0) * (args.rate or 1000.0)  # a trial's default: 10 s or less
    check_size(samples, args.substeps, what="--duration x --rate, --substeps")


def _options(args) -> dict:
    keys = (
        "duration",
        "rate",
        "amplitude",
        "f0",
        "f1",
        "frequency",
        "initial_position",
        "initial_velocity",
        "bias",
    )
    options = {k: getattr(args, k) for k in keys if getattr(args, k) is not None}
    return options


def _model(args):
    import dataclasses

    from .._errors import InputError
    from .._sensor import Sensor
    from ..documents.model import load_model

    if args.model is None:
        raise InputError("--model MODEL.json is required for this trial")
    model = load_model(args.model)
    if args.counts is not None or args.noise is not None:
        base = model.sensor or Sensor()
        resolution = base.resolution
        if args.counts is not None:
            if args.counts <= 0:
                raise InputError(f"--counts {args.counts} must be > 0")
            resolution = Sensor.encoder(args.counts).resolution
        noise = base.noise_std if args.noise is None else args.noise
        model = dataclasses.replace(model, sensor=Sensor(resolution, noise))
    return model


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from .._files import check_writable
    from .._mcap import read_recording, write_recording
    from ._rate import check_seed
    from ._text import printable

    check_writable(args.output, force=args.force)
    check_seed(args.seed)
    _check_options(args)
    if args.replay:
        from .._errors import InputError
        from .._synthetic import replay_recording

        recorded = read_recording(args.replay)
        for trial in recorded.trials:
            if "position" not in trial.channels:
                raise InputError(
                    f"trial {trial.name!r} has no position channel to replay "
                    f"(channels: {', '.join(trial.channels)})",
                    path=args.replay,
                )
        recording = replay_recording(_model(args), recorded, substeps=args.substeps)
        for trial in recording.trials:
            print(
                f"{printable(trial.name)}: relative position error {100 * trial.metadata['relative_error']:.4g} %"
            )
    elif args.trial == ["walking"] or "walking" in args.trial:
        recording = _walking(args)
    else:
        from .._synthetic import synthetic_recording

        recording = synthetic_recording(
            _model(args), args.trial, seed=args.seed, substeps=args.substeps, options=_options(args)
        )
    write_recording(args.output, recording, force=args.force)
    print(printable(f"wrote {args.output}: {', '.join(t.name for t in recording.trials)}"))
    return 0


def _walking(args):
    from .._errors import InputError

    if args.trial != ["walking"]:
        raise InputError("--trial walking cannot be combined with other trials in one file")
    try:
        from ..leg import simulate_walking
    except ImportError as e:
        raise InputError(f"the walking leg is not available ({e})") from None
    kwargs = {"speed": args.speed, "strides": args.strides}
    if args.model:
        kwargs["joints"] = _walking_joints(_model(args).joint, args.model)
    return simulate_walking(**kwargs)


# What a model file sets at the walking leg's knee: its friction. The inertia and gravity are
# the leg's own (MuJoCo links plus Elery et al.'s drive), so a model file of the free-swinging
# knee (inertia: links + drive) describes the same joint.
WALKING_KNEE_FIELDS = ("damping", "coulomb", "static", "stribeck_velocity", "offset")


def _walking_joints(joint, path):
    from .._errors import InputError
    from ..leg import elery_joints

    if joint.kind != "rotary":
        raise InputError("the walking leg's knee is rotary; the model is prismatic", path=path)
    if joint.friction == "lugre":
        raise InputError("the walking leg models friction by its steady state: use "
                         "viscous, coulomb or stribeck, not lugre", path=path)  # fmt: skip
    fields = {n: getattr(joint, n) for n in WALKING_KNEE_FIELDS}
    return elery_joints(friction=joint.friction, **fields)
