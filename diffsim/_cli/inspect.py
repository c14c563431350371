"""`diffsim inspect`: what a recording holds, trial by trial."""

from __future__ import annotations

import argparse

HELP = "show the trials, rates, gaps and channel ranges of a recording (or a ROS 2 bag's topics)"
COMPILES = False  # no JAX programs: no compilation cache

JITTER_TOLERANCE = 1e-3  # as diffsim.importers.clock: below it the clock is a grid


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="REC.mcap", help="a recording, or a ROS 2 bag")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from .._mcap import summarise_recording
    from ..importers.ros2 import bag_summary, is_ros2

    path = Path(args.recording)
    if path.is_file() and is_ros2(path):
        bag = bag_summary(path)
        if args.json:
            print(json.dumps(bag, indent=2))
        else:
            _print_bag(path, bag)
        return 0
    trials = summarise_recording(args.recording)  # message by message: constant memory
    if args.json:
        print(json.dumps(trials, indent=2))
    else:
        _print(trials)
    return 0


def _print(trials: list[dict]) -> None:
    import json

    from rich.console import Console
    from rich.table import Table

    from ._text import markup

    console = Console(highlight=False)
    for t in trials:
        gaps = ", ".join(f"{g['length']:.4g} s at {g['time']:.6g} s" for g in t["gaps"][:5])
        more = f" (+{len(t['gaps']) - 5} more)" if len(t["gaps"]) > 5 else ""
        console.print(
            f"[bold]{markup(t['name'])}[/bold]: {markup(t['kind'])}, {markup(t['joint'])}, "
            f"{t['samples']} samples, "
            f"{t['duration']:.6g} s at {t['rate']:.6g} Hz, {len(t['gaps'])} gap(s)"
            + (f": {gaps}{more}" if t["gaps"] else "")
            + (f", jitter {100 * t['jitter']:.3g} % rms" if t["jitter"] > JITTER_TOLERANCE else ""),
            soft_wrap=True,
        )
        table = Table()
        for column in ("channel", "unit", "min", "max"):
            table.add_column(column, justify="left" if column in ("channel", "unit") else "right")
        for role, c in t["channels"].items():
            table.add_row(markup(role), markup(c["unit"]), f"{c['min']:.6g}", f"{c['max']:.6g}")
        console.print(table)
        for key in ("source", "controller", "gravity", "time"):
            if key in t["metadata"]:
                console.print(f"{key}: {markup(json.dumps(t['metadata'][key]))}", soft_wrap=True)


def _print_bag(path, topics: list[dict]) -> None:
    """One line a topic (long type and field lists would not fit a table's columns)."""
    from ._text import printable

    print(f"{printable(path)}: a ROS 2 bag, {len(topics)} topic(s)")
    for t in topics:
        rate = "" if t["rate"] is None else f", {t['rate']:.5g} Hz"
        clock = "header.stamp" if t.get("stamped") else "log time"
        line = f"  {printable(t['topic'])}: {t['type']}, {t['messages']} messages{rate}, time from {clock}"
        if t.get("fields"):
            line += f"; fields: {', '.join(t['fields'])}"
        if t.get("joints"):
            line += f"; joints: {', '.join(t['joints'])}"
        print(printable(line))
    print("import with --channel ROLE=TOPIC.FIELD (a number) or ROLE=TOPIC.FIELD[JOINT or INDEX]")
