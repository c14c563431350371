"""README's main job (`.ci/main-job`) runs a second branch beside the EMPS chain: a failure in
either must end the job with that command's exit status, never a job that says it is done.

A stand-in `diffsim` on PATH (a shell script that fails for one subcommand) makes the checks
take seconds; the real commands are what `benchmarks/main_job_profile.py` times.
"""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

STAND_IN = """#!/usr/bin/env bash
echo "$*" >> "{log}"
[ "$1" = "{fail}" ] && exit {code}
exit 0
"""


def run_job(tmp_path: Path, fail: str, code: int) -> tuple[subprocess.CompletedProcess, str]:
    bin_dir, out = tmp_path / "bin", tmp_path / "out"
    bin_dir.mkdir()
    log = tmp_path / "calls.log"
    stand_in = bin_dir / "diffsim"
    stand_in.write_text(STAND_IN.format(log=log, fail=fail, code=code))
    stand_in.chmod(0o755)
    env = dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}")
    done = subprocess.run(
        ["bash", str(ROOT / ".ci" / "main-job"), str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    return done, log.read_text() if log.exists() else ""


def test_every_command_runs_and_the_job_says_done(tmp_path):
    done, calls = run_job(tmp_path, fail="none", code=0)
    assert done.returncode == 0, done.stderr
    assert "main job done" in done.stdout
    for command in ("inspect", "identify", "simulate", "passivity", "tune", "report", "export"):
        assert any(line.startswith(command) for line in calls.splitlines()), command


@pytest.mark.parametrize(("fail", "code"), [("export", 5), ("tune", 4)])
def test_a_failure_in_either_branch_ends_the_job_with_its_status(tmp_path, fail, code):
    # export runs in the background branch, tune in the EMPS chain.
    done, _ = run_job(tmp_path, fail=fail, code=code)
    assert done.returncode == code
    assert "main job done" not in done.stdout
    if fail == "export":
        assert "branch failed (exit 5" in done.stderr
