"""Ctrl-C during MCMC: the chain is saved between steps and the command prints one line.

emcee calls the log-posterior inside a bare `except:` that prints the walkers and a traceback
for any exception, KeyboardInterrupt included; `diffsim._interrupt.deferred_interrupt` holds
the SIGINT until the step is done. The resumed chain still equals an uninterrupted one.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from identify.bayes import _mcmc
from tests.conftest import ROOT, write_viscous_chirp

MEAN = np.array([1.0, -2.0])


def _gaussian(thetas):
    return -0.5 * np.sum((np.asarray(thetas) - MEAN) ** 2, axis=1)


def _start():
    return MEAN + 1e-2 * np.random.default_rng(0).standard_normal((8, 2))


def test_sigint_inside_the_likelihood_stops_after_the_step_quietly(tmp_path, capfd):
    # Python's own Ctrl-C handler, as in a fresh `diffsim` process (in the whole suite an
    # earlier test's import may leave another one installed).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    path = tmp_path / "ckpt.npz"
    calls = {"n": 0}

    def signalled(thetas):
        calls["n"] += 1
        if calls["n"] == 41:  # some 20 steps in (each step evaluates its moves' proposals)
            os.kill(os.getpid(), signal.SIGINT)  # arrives inside emcee's call, like a Ctrl-C
        return _gaussian(thetas)

    with pytest.raises(KeyboardInterrupt, match=r"^\d+ steps saved to .*ckpt\.npz$") as stop:
        _mcmc.run_chain(signalled, _start(), names=["a", "b"], steps=300, seed=5, checkpoint=path)
    out, err = capfd.readouterr()
    assert "Exception while calling your likelihood" not in out + err
    assert "Traceback" not in out + err
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with np.load(path) as f:  # the step the signal came in was finished, and kept
        assert f"{f['chain'].shape[0]} steps saved" in str(stop.value)
        assert 10 < f["chain"].shape[0] < 41
    resumed = _mcmc.run_chain(
        _gaussian, _start(), names=["a", "b"], steps=300, seed=5, checkpoint=path, resume=True,
        say=lambda m: None,
    )  # fmt: skip
    whole = _mcmc.run_chain(_gaussian, _start(), names=["a", "b"], steps=300, seed=5)
    np.testing.assert_array_equal(resumed.chain, whole.chain)


def test_sigterm_inside_the_likelihood_is_held_like_ctrl_c(tmp_path, capfd):
    """The CLI's SIGTERM handler raises Terminated; inside the chain it waits for the step's
    end as a Ctrl-C does, so emcee prints nothing, and the type (exit 143) survives."""
    from diffsim._interrupt import Terminated, raise_terminated

    calls = {"n": 0}

    def signalled(thetas):
        calls["n"] += 1
        if calls["n"] == 41:
            os.kill(os.getpid(), signal.SIGTERM)
        return _gaussian(thetas)

    before = signal.signal(signal.SIGTERM, raise_terminated)
    try:
        with pytest.raises(Terminated, match=r"^\d+ steps saved to .*ckpt\.npz$"):
            _mcmc.run_chain(
                signalled, _start(), names=["a", "b"], steps=300, seed=5,
                checkpoint=tmp_path / "ckpt.npz",
            )  # fmt: skip
        assert signal.getsignal(signal.SIGTERM) is raise_terminated
    finally:
        signal.signal(signal.SIGTERM, before)
    out, err = capfd.readouterr()
    assert "Exception while calling your likelihood" not in out + err
    assert "Traceback" not in out + err


def test_progress_reports_steps_target_acceptance_and_tau():
    seen = []
    _mcmc.run_chain(_gaussian, _start(), names=["a", "b"], steps=120, seed=1, progress=seen.append)
    assert [p.step for p in seen] == list(range(1, 121))
    assert all(p.target == 120 and not p.auto for p in seen)
    assert all(0.0 <= p.acceptance <= 1.0 for p in seen)
    assert np.isnan(seen[0].tau) and np.isfinite(seen[-1].tau) and seen[-1].tau > 0


def test_auto_progress_learns_its_target_from_tau():
    seen = []
    chain = _mcmc.run_chain(
        _gaussian, _start(), names=["a", "b"], steps="auto", seed=1, progress=seen.append,
        max_steps=1500,
    )  # fmt: skip
    assert seen[0].auto and seen[0].target is None  # before tau is estimated
    known = [p for p in seen if p.target is not None]
    assert known and all(p.auto for p in known)
    assert known[-1].target == pytest.approx(50 * chain.tau.max(), rel=0.3)


@pytest.mark.slow
def test_identify_mcmc_ctrl_c_prints_one_line_and_resume_finishes(tmp_path):
    """End to end: SIGINT once the first checkpoint is written (a real Ctrl-C reaches the
    process the same way); then the same command with --resume. Two fits in subprocesses:
    minutes on the loaded 2-core machine."""
    rec = tmp_path / "chirp.mcap"
    write_viscous_chirp(rec, duration=1.0, rate=200.0)
    command = [sys.executable, "-m", "diffsim", "identify", str(rec), "--friction", "viscous",
               "--mcmc", "--steps", "100000", "--walkers", "16", "-o", str(tmp_path / "m.json")]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    checkpoint = tmp_path / "m.mcmc-checkpoint.npz"
    deadline = time.monotonic() + 300
    while not checkpoint.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    # Off a terminal a line per checkpoint is logged (what a kill would keep); then one line.
    lines = [line for line in err.strip().splitlines() if not line.startswith("checkpoint: ")]
    assert len(lines) == 1, err
    assert lines[0].startswith("diffsim identify: interrupted: ") and "--resume" in lines[0]
    assert "Exception while calling" not in out and "Traceback" not in out
    assert not (tmp_path / "m.json").exists()
    with np.load(checkpoint) as f:
        saved = f["chain"].shape[0]
    assert f"{saved} steps saved" in lines[0]
    resumed = [*command[:-6], "--steps", str(saved + 20), "--walkers", "16", "--resume",
               "-o", str(tmp_path / "m.json")]  # fmt: skip
    done = subprocess.run(resumed, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    document = json.loads((tmp_path / "m.json").read_text())
    assert document["mcmc"]["resumed_from_step"] == saved
    assert document["mcmc"]["steps"] == saved + 20
    assert not checkpoint.exists()  # a finished run removes it
    assert "posterior (MCMC: 16 walkers" in done.stdout
