"""`diffsim export`: one trial of a recording as CSV, SI units, full float precision."""

from __future__ import annotations

import argparse

HELP = "write one trial of a recording as CSV (time first, one column per channel, SI units)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="REC.mcap")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    parser.add_argument("--trial", metavar="NAME", help="which trial (needed if several)")
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")


def run(args: argparse.Namespace) -> int:
    from .._errors import InputError
    from .._files import atomic_open, check_writable
    from .._mcap import read_recording

    check_writable(args.output, force=args.force)
    recording = read_recording(args.recording)
    names = [t.name for t in recording.trials]
    if args.trial is None and len(names) != 1:
        raise InputError(
            f"{len(names)} trials ({', '.join(names)}): choose one with --trial NAME",
            path=args.recording,
        )
    name = args.trial if args.trial is not None else names[0]
    if name not in names:
        raise InputError(f"no trial {name!r} (trials: {', '.join(names)})", path=args.recording)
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
