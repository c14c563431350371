"""`diffsim export`: a recording's channels as CSV, or an identified model for a simulator.

diffsim export REC.mcap -o OUT.csv [--trial NAME]
diffsim export MODEL.json -o JOINT.xml                              standalone MJCF
diffsim export MODEL.json --into ROBOT.xml --joint NAME -o OUT.xml  into the user's MJCF
diffsim export MODEL.json -o JOINT.urdf.xml --urdf                  standalone URDF
diffsim export MODEL.json --into ROBOT.urdf --joint NAME -o OUT.urdf
diffsim export MODEL.json --ranges 0.9 -o RANGES.json               randomization ranges
"""

from __future__ import annotations

import argparse
import sys

HELP = "write a recording's trial as CSV, or an identified model as MJCF, URDF or ranges"
COMPILES = False  # no JAX programs: no compilation cache

DESCRIPTION = """\
Two inputs, told apart by their name:

  REC.mcap    one trial of a recording as CSV (time first, one column per channel, SI units).
  MODEL.json  the identified joint (from diffsim identify) for another simulator:
                -o JOINT.xml                          a standalone MuJoCo model (MJCF)
                --into ROBOT.xml --joint NAME -o OUT  your MJCF, that joint's armature, damping,
                                                      frictionloss and actuator set
                --urdf -o JOINT.urdf.xml              a standalone URDF
                --into ROBOT.urdf --joint NAME -o OUT your URDF, that joint's <dynamics> and
                                                      <limit effort> set
                --ranges 0.9 -o RANGES.json           domain-randomization ranges (the central
                                                      90 % of the posterior, or of the
                                                      least-squares interval)
              Terms a format cannot hold (Stribeck, LuGre, cogging, ...) are warnings, and an
              XML comment names them.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = DESCRIPTION
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("input", metavar="REC.mcap | MODEL.json")
    parser.add_argument("-o", "--output", required=True, metavar="OUT")
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")
    rec = parser.add_argument_group("a recording")
    rec.add_argument("--trial", metavar="NAME", help="which trial (needed if several)")
    mod = parser.add_argument_group("a model")
    mod.add_argument("--into", metavar="ROBOT.xml|ROBOT.urdf", help="the robot to write into")
    mod.add_argument("--joint", metavar="NAME", help="the robot's joint to set (with --into)")
    mod.add_argument("--urdf", action="store_true", help="URDF (implied by --into *.urdf)")
    mod.add_argument("--ranges", type=float, metavar="MASS", help="randomization ranges")
    mod.add_argument("--rate", type=float, metavar="HZ",
                     help="controller rate for the MJCF timestep and delay (default: the "
                     "model's controller rate, else 1000)")  # fmt: skip
    mod.add_argument("--substeps", type=int, default=10,
                     help="MuJoCo steps per controller tick (default 10, as diffsim)")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from .._files import check_writable

    check_writable(args.output, force=args.force)
    if _is_model(args.input):
        return _model(args)
    _refuse(args, ("into", "joint", "urdf", "ranges", "rate"), "a model (MODEL.json)")
    return _recording(args)


def _is_model(path: str) -> bool:
    """MODEL.json by its name, or by its first character (a JSON object; MCAP is binary)."""
    if path.endswith(".json"):
        return True
    try:
        with open(path, "rb") as f:
            return f.read(64).lstrip()[:1] == b"{"
    except OSError:
        return False  # the recording reader says what is wrong with the path


def _refuse(args, names, what) -> None:
    from .._errors import InputError

    for name in names:
        if getattr(args, name) not in (None, False):
            raise InputError(f"--{name} applies to {what}, not to {args.input}")


def _model(args) -> int:
    import math
    from pathlib import Path

    from .. import export
    from .._errors import InputError
    from .._files import atomic_open, write_json
    from ..documents.model import load_model

    _refuse(args, ("trial",), "a recording (REC.mcap)")
    if args.rate is not None and not (math.isfinite(args.rate) and args.rate > 0):
        raise InputError(f"--rate {args.rate} must be a number of Hz > 0")
    if args.substeps < 1:
        raise InputError(f"--substeps {args.substeps} must be 1 or more")
    if (args.into is None) != (args.joint is None):
        raise InputError("--into ROBOT and --joint NAME go together")
    if args.into and Path(args.into).resolve() == Path(args.output).resolve():
        raise InputError("-o names the robot file; the input is never modified", path=args.into)
    model = load_model(args.input)
    if args.ranges is not None:
        _refuse(args, ("into", "urdf"), "MJCF or URDF, not --ranges")
        if not 0 < args.ranges < 1:
            raise InputError(f"--ranges {args.ranges} must be a probability in (0, 1), e.g. 0.9")
        samples, missing = export.posterior_samples(args.input, model.document)
        document, warnings = export.randomization_ranges(model, args.ranges, samples=samples)
        _warn(missing + warnings)
        write_json(args.output, document, force=args.force)
        print(f"wrote {args.output}: central {100 * args.ranges:g} % of {len(document['parameters'])}"
              f" parameters ({'posterior samples' if samples else 'no posterior samples'})")  # fmt: skip
        return 0
    urdf = args.urdf or (args.into or "").endswith(".urdf")
    if urdf and args.into:
        result = export.into_urdf(model, args.into, args.joint)
    elif urdf:
        result = export.joint_urdf(model)
    elif args.into:
        result = export.into_mjcf(model, args.into, args.joint, sample_rate=args.rate)
    else:
        result = export.joint_mjcf(model, sample_rate=args.rate, substeps=args.substeps)
    _warn(result.warnings)
    with atomic_open(args.output, "w", force=args.force) as f:
        f.write(result.text)
    where = f"{args.into}, joint {args.joint!r} set" if args.into else "standalone"
    print(f"wrote {args.output}: {'URDF' if urdf else 'MJCF'}, {where}; "
          f"{len(result.warnings)} warning(s)")  # fmt: skip
    return 0


def _warn(warnings) -> None:
    for line in warnings:
        print(f"diffsim export: warning: {line}", file=sys.stderr)


def _recording(args) -> int:
    from .._errors import InputError
    from .._files import atomic_open
    from .._mcap import read_recording

    recording = read_recording(args.input)
    names = [t.name for t in recording.trials]
    if args.trial is None and len(names) != 1:
        raise InputError(
            f"{len(names)} trials ({', '.join(names)}): choose one with --trial NAME",
            path=args.input,
        )
    name = args.trial if args.trial is not None else names[0]
    if name not in names:
        raise InputError(f"no trial {name!r} (trials: {', '.join(names)})", path=args.input)
    trial = recording.trial(name)
    header = ["time", *trial.channels]
    # tolist() gives Python floats, whose repr is the shortest text that reads back the same
    columns = [trial.time.tolist(), *(c.values.tolist() for c in trial.channels.values())]
    with atomic_open(args.output, "w", force=args.force) as f:
        f.write(",".join(header) + "\n")
        f.writelines(",".join(map(repr, row)) + "\n" for row in zip(*columns, strict=True))
    units = ", ".join(f"{role} [{c.unit}]" for role, c in trial.channels.items())
    from ._text import printable

    print(
        printable(f"wrote {args.output}: trial {name!r}, {trial.time.size} rows; time [s], {units}")
    )
    return 0
