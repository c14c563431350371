"""SIGKILL at random moments: `diffsim identify --mcmc` and `diffsim tune` in subprocesses.

After every kill: the output is absent or complete (it parses), the checkpoint loads, and it
holds all but the last checkpoint interval of what the killed run had done (each run prints a
line after each checkpoint it writes). `--resume` then continues, and the run that finally
completes equals an uninterrupted one: the MCMC chain bit for bit, the tuned gains too.

Each run starts a Python process that fits or compiles first (seconds on a quiet machine), so
these are slow; `test_chain_survives_random_kills` kills a bare emcee loop the same way, fast.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import diffsim
from tests.conftest import ROOT

CHECKPOINT = r"checkpoint: (?:iteration )?(\d+)"


class _Run:
    """A subprocess whose output lines are collected, with their arrival times."""

    def __init__(self, argv: list[str], cwd: Path):
        env = dict(os.environ, PYTHONUNBUFFERED="1", JAX_PLATFORMS="cpu")
        env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen(
            [sys.executable, *argv],
            cwd=cwd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self.times: list[float] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.times.append(time.monotonic())
            self.lines.append(line.rstrip("\n"))

    def matching(self, pattern: str) -> list[int]:
        return [i for i, line in enumerate(self.lines) if re.search(pattern, line)]

    def wait_for(self, pattern: str, count: int, timeout: float = 600) -> bool:
        """Until `count` lines match (True) or the process ends (False)."""
        deadline = time.monotonic() + timeout
        while len(self.matching(pattern)) < count:
            if self.proc.poll() is not None:
                self._reader.join(5)
                return len(self.matching(pattern)) >= count
            assert time.monotonic() < deadline, f"no {pattern!r} in {timeout} s: {self.lines[-5:]}"
            time.sleep(0.005)
        return True

    def kill(self) -> bool:
        """SIGKILL; True if it was still running."""
        alive = self.proc.poll() is None
        if alive:
            os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait()
        self._reader.join(5)
        return alive

    def finish(self, timeout: float = 600) -> int:
        code = self.proc.wait(timeout)
        self._reader.join(5)
        return code

    def numbers(self, pattern: str) -> list[int]:
        return [int(m.group(1)) for line in self.lines if (m := re.search(pattern, line))]


def kill_and_resume(fresh, resume, cwd, *, read_checkpoint, check_output, every, kills, seed):
    """Kill `kills` runs at random moments inside their checkpointed loop: 2 to 4 of their
    checkpoints, then a uniform fraction of an interval on (so kills land at every phase of an
    interval, writes included). Check what each left; the next run resumes from it. Returns
    one record per kill."""
    rng = np.random.default_rng(seed)
    records, checkpoint_steps = [], None
    for _ in range(kills):
        run = _Run(resume if checkpoint_steps is not None else fresh, cwd)
        after = int(rng.integers(2, 5))
        assert run.wait_for(CHECKPOINT, after), f"finished early: {run.lines[-3:]}"
        # A uniform fraction of one interval (the last one's length) after checkpoint `after`.
        lines = run.matching(CHECKPOINT)
        last, before = run.times[lines[after - 1]], run.times[lines[after - 2]]
        time.sleep(max(0.0, last + rng.uniform(0.0, 1.0) * (last - before) - time.monotonic()))
        assert run.kill(), "the run finished before the kill"
        check_output()  # none, or complete
        resumed = run.numbers(r"resuming (?:tuning at iteration )?(\d+)")
        if checkpoint_steps is not None:
            assert resumed == [checkpoint_steps], run.lines[:5]
        printed = run.numbers(CHECKPOINT)
        steps = read_checkpoint()
        # The file is the last checkpoint printed, or the next one if the kill fell between
        # its rename and its line: the killed run had done less than one interval more.
        assert steps in (printed[-1], printed[-1] + every), (steps, printed)
        # A kill inside an atomic write can leave its hidden temporary file, never a torn one.
        litter = sorted(p.name for p in cwd.glob(".*.tmp"))
        records.append(
            {"printed": printed[-1], "checkpoint": steps, "resumed": resumed, "litter": litter}
        )
        checkpoint_steps = steps
    return records


# -- a bare emcee loop (fast) -------------------------------------------------------------------

CHAIN = textwrap.dedent(
    """
    import sys
    import numpy as np
    from identify.bayes import _mcmc
    from diffsim._files import atomic_open

    def log_prob(x):
        return -0.5 * np.sum((x / np.array([1.0, 2.0, 0.5])) ** 2, axis=1)

    out, resume = sys.argv[1], sys.argv[2] == "resume"
    initial = 1e-2 * np.random.default_rng(0).standard_normal((16, 3))
    chain = _mcmc.run_chain(log_prob, initial, names=list("abc"), steps=4000, seed=7,
                            checkpoint=out + ".ckpt.npz", resume=resume, checkpoint_every=50,
                            say=print)  # the library prints nothing by itself
    with atomic_open(out, "wb", force=True) as f:
        np.savez(f, chain=chain.chain, log_prob=chain.log_prob)
    """
)


def test_chain_survives_random_kills(tmp_path):
    script = tmp_path / "chain.py"
    script.write_text(CHAIN)
    out, ckpt = tmp_path / "chain.npz", tmp_path / "chain.npz.ckpt.npz"

    def steps():
        with np.load(ckpt) as f:
            chain = f["chain"]
        assert chain.shape[1:] == (16, 3) and np.all(np.isfinite(chain))
        return int(chain.shape[0])

    def no_output():
        assert not out.exists()

    records = kill_and_resume(
        [str(script), str(out), "fresh"],
        [str(script), str(out), "resume"],
        tmp_path,
        read_checkpoint=steps,
        check_output=no_output,
        every=50,
        kills=3,
        seed=1,
    )
    print("kills:", records)
    assert _Run([str(script), str(out), "resume"], tmp_path).finish(300) == 0
    with np.load(out) as f:
        resumed = f["chain"]
    whole = tmp_path / "whole"
    whole.mkdir()
    assert _Run([str(script), str(whole / "chain.npz"), "fresh"], whole).finish(300) == 0
    with np.load(whole / "chain.npz") as f:
        assert np.array_equal(resumed, f["chain"]) and resumed.shape[0] == 4000


# -- diffsim identify --mcmc and diffsim tune (slow) ------------------------------------------


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A 1 s synthetic chirp of a viscous joint; a model and an 8-sample posterior to tune."""
    root = tmp_path_factory.mktemp("inputs")
    model = diffsim.parse_model(
        {
            "version": 1,
            "joint": "rotary",
            "friction": "viscous",
            "parameters": {"inertia": {"value": 0.05}, "damping": {"value": 0.2}},
            "sensor": {"resolution": 0.0, "noise_std": 1e-3},
        }
    )
    options = {"duration": 1.0, "rate": 200.0, "amplitude": 0.5, "f0": 0.2, "f1": 10.0}
    rec = root / "chirp.mcap"
    diffsim.write_recording(
        rec, diffsim.synthetic_recording(model, ["chirp"], seed=1, options=options)
    )
    plant = root / "MODEL.json"
    plant.write_text(json.dumps(diffsim.model_document(diffsim.Joint(inertia=0.07, damping=0.42))))
    posterior = root / "SAMPLES.npz"
    rng = np.random.default_rng(0)
    np.savez(posterior, samples=rng.normal([0.42, 0.07], [0.02, 0.002], (8, 2)), names=["damping", "inertia"])  # fmt: skip
    return {"recording": rec, "model": plant, "posterior": posterior}


def _cli(*args) -> list[str]:
    return ["-m", "diffsim", *map(str, args)]


@pytest.mark.slow
def test_identify_mcmc_survives_random_kills(inputs, tmp_path):
    work, whole = tmp_path / "killed", tmp_path / "whole"
    work.mkdir(), whole.mkdir()
    command = _cli(inputs["recording"], "--friction", "viscous", "-o", "m.json", "--mcmc")
    command = [command[0], command[1], "identify", *command[2:], "--steps", "2000", "--seed", "3",
               "--keep-checkpoint"]  # fmt: skip
    ckpt = work / "m.mcmc-checkpoint.npz"

    def steps():
        from identify.bayes._mcmc import read_checkpoint

        with np.load(ckpt) as f:  # "walkers=N;theta=a,b,...;problem=HEX"
            walkers, names, problem = str(f["fingerprint"]).split(";")
        names = names.removeprefix("theta=").split(",")
        walkers, problem = int(walkers.removeprefix("walkers=")), problem.removeprefix("problem=")
        backend = read_checkpoint(ckpt, names, walkers, problem)
        assert np.all(np.isfinite(backend.chain)) and np.all(np.isfinite(backend.log_prob))
        return backend.iteration

    def output_complete():
        for path in (work / "m.json", work / "m.posterior.npz"):
            assert not path.exists(), "killed during sampling: nothing is written yet"

    records = kill_and_resume(
        command,
        [*command, "--resume", "--force"],
        work,
        read_checkpoint=steps,
        check_output=output_complete,
        every=100,
        kills=3,
        seed=2,
    )
    print("identify --mcmc kills:", records)
    assert _Run([*command, "--resume", "--force"], work).finish(600) == 0
    assert _Run(command, whole).finish(600) == 0
    document = json.loads((work / "m.json").read_text())
    assert document["mcmc"]["resumed_from_step"] == records[-1]["checkpoint"]
    with np.load(work / "m.mcmc-checkpoint.npz") as a, np.load(whole / "m.mcmc-checkpoint.npz") as b:  # fmt: skip
        assert np.array_equal(a["chain"], b["chain"]) and a["chain"].shape[0] == 2000
        assert np.array_equal(a["log_prob"], b["log_prob"])
    with np.load(work / "m.posterior.npz") as a, np.load(whole / "m.posterior.npz") as b:
        assert np.array_equal(a["samples"], b["samples"])


@pytest.mark.slow
def test_tune_survives_random_kills(inputs, tmp_path):
    work, whole = tmp_path / "killed", tmp_path / "whole"
    work.mkdir(), whole.mkdir()
    command = _cli(
        "tune", inputs["model"], "--rate", "1000", "--task", "impedance", "--posterior",
        inputs["posterior"], "--target-stiffness", "100", "--target-damping", "0.5",
        "--amplitude", "10", "--duration", "0.3", "--substeps", "2", "--maxiter", "200",
        "--checkpoint-every", "5", "-o", "g.json",
    )  # fmt: skip
    ckpt = work / "g.tune-checkpoint.npz"

    def iteration():
        # Leaves of (x, ProxGradState(iter_num, stepsize, error, velocity, t), reference).
        with np.load(ckpt) as f:
            assert np.all(np.isfinite(f["leaf_0"])) and f["leaf_0"].shape == (2,)
            return int(f["leaf_1"])

    def no_output():
        assert not (work / "g.json").exists()

    records = kill_and_resume(
        command,
        [*command, "--resume"],
        work,
        read_checkpoint=iteration,
        check_output=no_output,
        every=5,
        kills=4,
        seed=3,
    )
    print("tune kills:", records)
    assert _Run([*command, "--resume"], work).finish(600) == 0
    assert _Run(command, whole).finish(600) == 0
    a, b = (json.loads((d / "g.json").read_text()) for d in (work, whole))
    assert a["optimiser"]["resumed_from_iteration"] == records[-1]["checkpoint"]
    assert a["gains"] == b["gains"] and a["optimiser"]["iterations"] == 200
