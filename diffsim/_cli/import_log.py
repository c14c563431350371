"""`diffsim import`: a CSV, TXT or MAT log or a ROS 2 bag into a recording (.mcap), through a
column mapping."""

from __future__ import annotations

import argparse
import sys

HELP = "import a CSV, TXT or MAT log or a ROS 2 bag into a recording (.mcap)"
COMPILES = False  # no JAX programs: no compilation cache


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from .._recording import JOINTS, KINDS  # one list of each, the recordings' own

    parser.add_argument(
        "src",
        metavar="SRC",
        help="the log: .csv, .txt (any delimiter), .mat, or a ROS 2 bag (.mcap)",
    )
    parser.add_argument("-o", "--output", required=True, metavar="OUT.mcap")
    parser.add_argument(
        "--kind",
        required=True,
        choices=KINDS,
        metavar="KIND",
        help="trial kind: " + ", ".join(KINDS),
    )
    parser.add_argument(
        "--joint",
        default="rotary",
        choices=JOINTS,
        help="the joint's type: rotary (rad, N m) or prismatic (m, N) (default rotary); "
        "in `identify`, --joint names a leg joint (knee, ankle) instead",
    )
    parser.add_argument("--rate", type=float, metavar="HZ", help="sample rate, if no time column")
    parser.add_argument(
        "--skip-rows", type=int, default=0, metavar="N", help="lines to drop before any header"
    )
    parser.add_argument("--name", metavar="TRIAL", help="trial name (default: the file's stem)")
    parser.add_argument(
        "--channel",
        action="append",
        required=True,
        metavar="ROLE=SOURCE[*SCALE][:UNIT]",
        help="map a column (name or 0-based index), a MAT variable (data[1]: its column 1; "
        "log.q: a struct field) or a bag's TOPIC.FIELD[KEY] to a role, e.g. torque=vir*gtau, "
        "position=0:deg, position=/joint_states.position[knee]; repeat for each channel",
    )
    parser.add_argument(
        "--controller",
        metavar="JSON",
        help='the controller that produced the log, e.g. \'{"type": "cascade", "kp": 160.18}\'',
    )
    parser.add_argument(
        "--gravity",
        choices=("on", "off"),
        help="whether gravity acts on the joint (default: on for free_swing and walking)",
    )
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")


def run(args: argparse.Namespace) -> int:
    import warnings

    from .._errors import InputError
    from .._files import check_finite, check_writable, parse_json
    from .._importers import import_log_to
    from ._text import printable

    check_writable(args.output, force=args.force)  # before any work
    controller = None
    if args.controller is not None:
        try:
            controller = parse_json(args.controller)
        except ValueError as e:
            raise InputError(f"--controller is not JSON: {e}") from None
        if not isinstance(controller, dict):
            raise InputError("--controller must be a JSON object, e.g. '{\"kp\": 1.0}'")
        check_finite(controller, "--controller")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        trial = import_log_to(  # read, checked and written a block at a time
            args.output,
            args.src,
            kind=args.kind,
            joint=args.joint,
            rate=args.rate,
            skip_rows=args.skip_rows,
            channels=args.channel,
            name=args.name,
            controller=controller,
            gravity=None if args.gravity is None else args.gravity == "on",
            force=args.force,
        )
    for w in caught:  # one line each, without Python's file:line prefix
        print(f"diffsim import: warning: {printable(w.message)}", file=sys.stderr)
    if args.kind == "closed_loop" and controller is None:
        print(
            f"diffsim import: warning: {printable(args.src)}: a closed_loop log without --controller: "
            "identify would fit it as open-loop playback of its recorded torque (no feedback "
            "from the simulated position), and warns so; give the controller that made it, "
            'e.g. --controller \'{"type": "cascade", "kp": ..., "kv": ...}\'',
            file=sys.stderr,
        )
    print(
        printable(
            f"wrote {args.output}: trial {trial.name!r} ({trial.kind}, {trial.joint}), "
            f"{trial.samples} samples over {trial.last - trial.first:.6g} s, "
            + ", ".join(f"{role} [{unit}]" for role, unit in trial.units.items())
        )
    )
    return 0
