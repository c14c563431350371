"""Checkpoints and output sets: never overwritten silently, refused when they belong to other
data or are corrupt, `--steps auto` resumed equals the uninterrupted run, the outputs of a run
appear together or not at all, and SIGTERM checkpoints like Ctrl-C and exits 143."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from diffsim import InputError
from diffsim._files import atomic_open, output_set, write_json
from identify.bayes import _mcmc
from tests.conftest import ROOT
from tests.test_mcmc import _start, gaussian

NAMES = list("abc")


def _interrupted_after(steps: int, walkers: int = 32):
    """gaussian, raising KeyboardInterrupt once `steps` steps of every walker are done."""
    rows = {"n": 0}

    def log_prob(thetas):
        if rows["n"] == walkers * (1 + steps):
            raise KeyboardInterrupt
        rows["n"] += len(thetas)
        return gaussian(thetas)

    return log_prob


@pytest.fixture(scope="module")
def whole():
    return _mcmc.run_chain(gaussian, _start(), names=NAMES, steps="auto", seed=2)


@pytest.mark.parametrize(
    "kill_at",
    [137, pytest.param(500, marks=pytest.mark.slow), pytest.param(1290, marks=pytest.mark.slow)],
)
def test_steps_auto_resumed_is_the_uninterrupted_run(kill_at, whole, tmp_path):
    """Kills before, at and after a block end (500 steps): the stopping rule sees the same
    chain. (Before: the rule counted blocks from the resume, and started without the last
    block's tau: 6 300 steps against 6 000.)"""
    path = tmp_path / "ckpt.npz"
    with pytest.raises(KeyboardInterrupt):
        _mcmc.run_chain(
            _interrupted_after(kill_at), _start(), names=NAMES, steps="auto", seed=2,
            checkpoint=path, say=lambda m: None,
        )  # fmt: skip
    resumed = _mcmc.run_chain(
        gaussian, _start(), names=NAMES, steps="auto", seed=2, checkpoint=path, resume=True,
        say=lambda m: None,
    )  # fmt: skip
    assert resumed.resumed_from == kill_at and resumed.steps == whole.steps
    np.testing.assert_array_equal(resumed.chain, whole.chain)
    assert resumed.converged == whole.converged


def _checkpoint(tmp_path, problem="p1"):
    path = tmp_path / "ckpt.npz"
    _mcmc.run_chain(
        gaussian, _start(), names=NAMES, steps=20, checkpoint=path, problem=problem,
        say=lambda m: None,
    )  # fmt: skip
    return path


def test_a_checkpoint_of_other_data_is_refused(tmp_path):
    path = _checkpoint(tmp_path, problem="digest-of-recording-A")
    with pytest.raises(InputError, match="other data, model or options"):
        _mcmc.read_checkpoint(path, NAMES, 32, "digest-of-recording-B")
    assert _mcmc.read_checkpoint(path, NAMES, 32, "digest-of-recording-A").iteration == 20


def _rewrite(path, **changes):
    with np.load(path) as f:
        data = {k: f[k] for k in f.files}
    data.update(changes)
    for key in [k for k, v in changes.items() if v is None]:
        del data[key]
    np.savez(path, **data)


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"chain": None}, "'chain' is missing"),
        ({"random_gauss": None}, "'random_gauss' is missing"),
        ({"chain": np.full((20, 32, 3), np.nan)}, "NaN or inf"),
        ({"log_prob": np.zeros((19, 32))}, "'log_prob' has a wrong shape"),
        ({"chain": np.zeros((20, 32))}, "not [steps, walkers, theta]"),
        ({"random_keys": np.zeros(3, dtype=np.uint32)}, "'random_keys' has a wrong shape"),
        ({"fingerprint": np.array(5)}, "'fingerprint' is missing or wrong"),
        ({"chain": np.array([{"a": 1}] * 3, dtype=object)}, "pickle"),
    ],
)
def test_a_corrupt_checkpoint_is_an_input_error(change, fragment, tmp_path):
    path = _checkpoint(tmp_path)
    _rewrite(path, **change)
    with pytest.raises(InputError, match=None) as e:
        _mcmc.read_checkpoint(path, NAMES, 32, "p1")
    assert fragment in str(e.value) and str(path) in str(e.value)


def test_a_fresh_run_never_replaces_a_checkpoint_without_force(tmp_path):
    from identify.bayes._request import mcmc_request

    out = tmp_path / "m.json"
    (tmp_path / "m.mcmc-checkpoint.npz").write_bytes(b"700 steps of work")
    with pytest.raises(InputError, match="pass resume to continue it or force"):
        mcmc_request(out)
    assert mcmc_request(out, resume=True).resume and mcmc_request(out, force=True).force


def test_resume_completes_a_half_written_set(tmp_path):
    """Samples renamed, MODEL.json not (a kill between the renames): --resume redoes them; a
    complete set (MODEL.json there) still needs --force."""
    from identify.bayes._request import mcmc_request

    out = tmp_path / "m.json"
    (tmp_path / "m.mcmc-checkpoint.npz").write_bytes(b"chain")
    (tmp_path / "m.posterior.npz").write_bytes(b"samples")
    assert mcmc_request(out, resume=True).resume
    out.write_text("{}")
    with pytest.raises(InputError, match="exists; pass force"):
        mcmc_request(out, resume=True)


def test_an_output_set_appears_whole_or_not_at_all(tmp_path):
    a, b, ckpt = tmp_path / "m.posterior.npz", tmp_path / "m.json", tmp_path / "c.npz"
    with pytest.raises(ValueError), output_set():
        with atomic_open(a, "wb") as f:
            f.write(b"samples")
        with atomic_open(ckpt, "wb", immediate=True) as f:  # a checkpoint: written at once
            f.write(b"chain")
        assert not a.exists() and ckpt.exists()
        write_json(b, {"x": float("nan")})  # a failure after the first file was written
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.npz"]  # no temporaries either
    with output_set():
        with atomic_open(a, "wb") as f:
            f.write(b"samples")
        write_json(b, {"x": 1.0})
    assert a.read_bytes() == b"samples" and b.stat().st_mtime_ns >= a.stat().st_mtime_ns


SIGTERMED = textwrap.dedent(
    """
    import sys, types
    import numpy as np
    import diffsim._cli as cli
    from identify.bayes import _mcmc

    def run(args):
        log_prob = lambda x: -0.5 * np.sum(x**2, axis=1)
        initial = 1e-2 * np.random.default_rng(0).standard_normal((16, 3))
        _mcmc.run_chain(log_prob, initial, names=list("abc"), steps=10**7, seed=1,
                        checkpoint=sys.argv[1], checkpoint_every=50)
        return 0

    command = types.ModuleType("long_chain")
    command.HELP, command.add_arguments, command.run = "a long chain", lambda p: None, run
    sys.modules["long_chain"] = command
    cli.commands = lambda: {"chain": "long_chain"}
    sys.exit(cli.main(["chain"]))
    """
)


def test_sigterm_checkpoints_like_ctrl_c_and_exits_143(tmp_path):
    script, ckpt = tmp_path / "chain.py", tmp_path / "ckpt.npz"
    script.write_text(SIGTERMED)
    env = dict(os.environ, PYTHONUNBUFFERED="1", JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, str(script), str(ckpt)], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not ckpt.exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    # One line, from the chain's own interruption: how many steps the checkpoint holds.
    (line,) = err.splitlines()
    assert line.startswith("diffsim chain: terminated: ") and line.endswith(f"saved to {ckpt}"), err
    steps = int(line.removeprefix("diffsim chain: terminated: ").split()[0])
    with np.load(ckpt) as f:
        assert f["chain"].shape[0] == steps and steps >= 50


def test_a_fresh_tuning_never_replaces_its_checkpoint_without_force(tmp_path, capsys):
    from diffsim import Joint, model_document
    from diffsim._cli import main

    model = tmp_path / "MODEL.json"
    model.write_text(__import__("json").dumps(model_document(Joint(inertia=0.07, damping=0.42))))
    checkpoint = tmp_path / "GAINS.tune-checkpoint.npz"
    checkpoint.write_bytes(b"40 iterations of work")
    argv = ["tune", str(model), "--rate", "1000", "--task", "track", "-o", str(tmp_path / "GAINS.json")]  # fmt: skip
    assert main(argv) == 2
    assert "pass --resume to continue it or --force" in capsys.readouterr().err
    assert checkpoint.read_bytes() == b"40 iterations of work"
