"""Time each command of README's main job (`.ci/main-job`): wall and CPU seconds per command.

    python benchmarks/main_job_profile.py [--out DIR] [--json rows.json]

Runs `.ci/main-job` with a `diffsim` on PATH that runs this checkout's `python -m diffsim`
and records, per command, the wall time and the CPU seconds (user + sys) of its process, and
the whole job's wall time (its second branch runs beside the EMPS chain, so it is less than the
commands' sum). CPU seconds are the figure to compare on a shared machine: other work inflates the wall time, not
them (much). The compilation cache is whatever the environment says
(DIFFSIM_COMPILATION_CACHE=0 for a cold run, =DIR for a cache of its own).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# The shim: one diffsim command, timed by its own rusage, appended to $MAIN_JOB_LOG.
SHIM = """#!{python}
import json, os, resource, subprocess, sys, time
start = time.perf_counter()
code = subprocess.call([{python!r}, "-m", "diffsim", *sys.argv[1:]])
wall = time.perf_counter() - start
used = resource.getrusage(resource.RUSAGE_CHILDREN)
with open(os.environ["MAIN_JOB_LOG"], "a") as log:
    log.write(json.dumps({{"command": " ".join(sys.argv[1:3]), "argv": sys.argv[1:],
        "wall": wall, "user": used.ru_utime, "sys": used.ru_stime, "rc": code}}) + "\\n")
sys.exit(code)
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="the main job's output folder (default: a temporary one)")
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        shim = Path(scratch) / "diffsim"
        shim.write_text(SHIM.format(python=sys.executable))
        shim.chmod(0o755)
        log = Path(scratch) / "log.jsonl"
        env = dict(os.environ, MAIN_JOB_LOG=str(log), PATH=f"{scratch}:{os.environ['PATH']}")
        env["PYTHONPATH"] = f"{ROOT}:{env['PYTHONPATH']}" if env.get("PYTHONPATH") else str(ROOT)
        out = args.out or str(Path(scratch) / "out")
        Path(out).mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        with open(Path(out) / "main-job.log", "w") as transcript:  # what it printed
            code = subprocess.call(
                [str(ROOT / ".ci" / "main-job"), out], env=env, stdout=transcript, stderr=transcript
            )
        job = time.perf_counter() - start
        rows = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    print("| command | wall [s] | CPU user+sys [s] | exit |\n|---|---:|---:|---:|")
    for row in rows:
        cpu = row["user"] + row["sys"]
        print(f"| `diffsim {row['command']}` | {row['wall']:.1f} | {cpu:.1f} | {row['rc']} |")
    wall = sum(r["wall"] for r in rows)
    cpu = sum(r["user"] + r["sys"] for r in rows)
    print(f"| sum of the {len(rows)} commands | {wall:.1f} | {cpu:.1f} | {code} |")
    # Some commands run side by side (the job's second branch), so its wall time is its own.
    print(f"| the job, `time .ci/main-job` | {job:.1f} | | {code} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return code


if __name__ == "__main__":
    sys.exit(main())
