"""`diffsim inspect`: what a recording holds, trial by trial."""

from __future__ import annotations

import argparse

HELP = "show the trials, rates, gaps and channel ranges of a recording"

GAP_FACTOR = 1.5  # a spacing above 1.5 x the median is a gap (a dropped sample at least)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="REC.mcap")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def summary(recording) -> list[dict]:
    """Per trial: name, kind, joint, duration [s], rate [Hz], samples, gaps, channels."""
    import numpy as np

    out = []
    for trial in recording.trials:
        spacing = np.diff(trial.time)
        median = float(np.median(spacing))
        gaps = np.flatnonzero(spacing > GAP_FACTOR * median)
        out.append(
            {
                "name": trial.name,
                "kind": trial.kind,
                "joint": trial.joint,
                "duration": trial.duration,
                "rate": 1.0 / median,
                "samples": int(trial.time.size),
                "gaps": [{"time": float(trial.time[k]), "length": float(spacing[k])} for k in gaps],
                "channels": {
                    role: {
                        "unit": c.unit,
                        "min": float(np.min(c.values)),
                        "max": float(np.max(c.values)),
                    }
                    for role, c in trial.channels.items()
                },
                "metadata": dict(trial.metadata),
            }
        )
    return out


def run(args: argparse.Namespace) -> int:
    import json

    from .._mcap import read_recording

    trials = summary(read_recording(args.recording))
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
            + (f": {gaps}{more}" if t["gaps"] else ""),
            soft_wrap=True,
        )
        table = Table()
        for column in ("channel", "unit", "min", "max"):
            table.add_column(column, justify="left" if column in ("channel", "unit") else "right")
        for role, c in t["channels"].items():
            table.add_row(markup(role), markup(c["unit"]), f"{c['min']:.6g}", f"{c['max']:.6g}")
        console.print(table)
        for key in ("source", "controller"):
            if key in t["metadata"]:
                console.print(f"{key}: {markup(json.dumps(t['metadata'][key]))}", soft_wrap=True)
