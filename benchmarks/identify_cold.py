"""`diffsim identify` on a 20 s chirp in a fresh process: wall and CPU seconds, without the
compilation cache, filling it, and from it.

    python benchmarks/identify_cold.py [--checkout DIR ...] [--repeats N]

Makes the chirp with `diffsim simulate` (README's knee.json, 16384-count encoder, 1e-4 rad
noise), then runs `diffsim identify CHIRP --friction stribeck` for each checkout (default:
this one) in turn, interleaved so that the machine's load falls on all alike. CPU seconds
(user + sys of the child) are the figure to compare on a shared machine; the load is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _readme import knee_model  # this directory is the script's: first on sys.path

ROOT = Path(__file__).resolve().parent.parent


def diffsim(checkout: Path, args: list[str], cache: str) -> tuple[float, float]:
    """(wall, CPU) [s] of one `diffsim` command from `checkout` in a fresh process."""
    env = dict(os.environ, PYTHONPATH=str(checkout), DIFFSIM_COMPILATION_CACHE=cache)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "diffsim", *args], env=env, check=True, stdout=subprocess.DEVNULL
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkout", action="append", type=Path, help="default: this one")
    parser.add_argument("--repeats", type=int, default=1, help="cold runs per checkout")
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args()
    checkouts = args.checkout or [ROOT]
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        (work / "knee.json").write_text(json.dumps(knee_model()))
        chirp = str(work / "chirp.mcap")
        diffsim(checkouts[0], [
            "simulate", "--model", str(work / "knee.json"), "--trial", "chirp", "--amplitude",
            "2", "--counts", "16384", "--noise", "1e-4", "--seed", "1", "-o", chirp,
        ], "0")  # fmt: skip
        fit = ["identify", chirp, "--friction", "stribeck", "-o", str(work / "m.json"), "--force"]
        print(f"load before: {os.getloadavg()}")
        runs = [("no cache", "0")] * args.repeats + [("filling the cache", ""), ("from it", "")]
        for label, cache in runs:
            for i, checkout in enumerate(checkouts):
                folder = cache or str(work / f"cache{i}")
                wall, cpu = diffsim(checkout, fit, folder)
                rows.append(dict(checkout=str(checkout), cache=label, wall=wall, cpu=cpu))
                print(f"| {checkout} | {label} | {wall:.2f} | {cpu:.2f} |", flush=True)
        print(f"load after: {os.getloadavg()}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
