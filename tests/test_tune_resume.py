"""Tuning checkpoints: a resumed run takes the iterates of an uninterrupted one, bit for bit;
a checkpoint of another problem, or none, is refused; the CLI's --resume continues it."""

import json

import numpy as np
import pytest

import diffsim
import tune
from diffsim._cli import main
from tune._checkpoint import checkpoint_path

RATE = 1000.0
JOINT = diffsim.Joint(inertia=0.07, damping=0.42, coulomb=0.1, friction="coulomb")
SAMPLES = np.random.default_rng(2).normal([0.42, 0.07], [0.02, 0.002], (6, 2))
NAMES = ("damping", "inertia")


def _task(duration=0.25):
    return tune.Task(tune.default_reference(RATE, duration=duration), "track", substeps=2)


def _tune(**options):
    return tune.tune(
        JOINT,
        _task(),
        structure="friction_feedforward",
        samples=SAMPLES,
        names=NAMES,
        constraints=tune.Constraints(margin=0.04),
        solver=tune.Solver(**options),
    )


def test_resumed_tuning_equals_an_uninterrupted_run(tmp_path):
    whole = _tune(maxiter=12)
    path = tmp_path / "ckpt.npz"
    cut = _tune(maxiter=12, checkpoint=path, checkpoint_every=3)
    # Cutting the loop every 3 iterations changes no bit of the iterates.
    assert cut.gains == whole.gains and cut.optimiser == whole.optimiser
    first = _tune(maxiter=7, checkpoint=path, checkpoint_every=3)
    # (The gains may agree: both runs can return their best feasible point, the start.)
    assert first.optimiser["iterations"] == 7
    assert first.optimiser["residual"] != whole.optimiser["residual"]
    resumed = _tune(maxiter=12, checkpoint=path, checkpoint_every=3, resume=True)
    assert resumed.optimiser["resumed_from_iteration"] == 7
    assert resumed.gains == whole.gains
    assert resumed.optimiser["residual"] == whole.optimiser["residual"]
    assert resumed.performance == pytest.approx(whole.performance, rel=1e-12)


def test_resume_refuses_another_problem_or_no_checkpoint(tmp_path):
    path = tmp_path / "ckpt.npz"
    with pytest.raises(diffsim.InputError, match="no checkpoint"):
        _tune(maxiter=3, checkpoint=path, resume=True)
    _tune(maxiter=3, checkpoint=path, checkpoint_every=2)
    with pytest.raises(diffsim.InputError, match="another tuning problem"):
        tune.tune(
            JOINT,
            _task(),
            structure="friction_feedforward",
            samples=SAMPLES * 1.01,  # another posterior
            names=NAMES,
            constraints=tune.Constraints(margin=0.04),
            solver=tune.Solver(maxiter=5, checkpoint=path, resume=True),
        )
    path.write_bytes(b"PK\x03\x04 not an npz")
    with pytest.raises(diffsim.InputError, match="not a readable checkpoint"):
        _tune(maxiter=5, checkpoint=path, resume=True)


def test_cli_checkpoints_and_resumes(tmp_path, capsys):
    joint = diffsim.Joint(inertia=0.07, damping=0.42)
    doc = diffsim.model_document(joint)
    model = tmp_path / "MODEL.json"
    model.write_text(json.dumps(doc))
    out = tmp_path / "GAINS.json"
    args = ["tune", str(model), "--rate", "1000", "--task", "track", "--duration", "0.25"]
    assert main([*args, "-o", str(out), "--maxiter", "9", "--checkpoint-every", "4"]) == 0
    whole = json.loads(out.read_text())
    printed = capsys.readouterr().out
    assert "checkpoint: iteration 4 of 9" in printed and "checkpoint: iteration 8 of 9" in printed
    # The checkpoint of a run stopped at 5 iterations, continued to 9.
    part = tmp_path / "PART.json"
    assert not checkpoint_path(out).exists()  # a finished run removes it, unless kept
    assert main([*args, "-o", str(part), "--maxiter", "5", "--checkpoint-every", "4", "--keep-checkpoint"]) == 0  # fmt: skip
    assert checkpoint_path(part).exists()
    part.unlink()
    assert (
        main([*args, "-o", str(part), "--maxiter", "9", "--checkpoint-every", "4", "--resume"]) == 0
    )
    assert "resuming tuning at iteration 5" in capsys.readouterr().out
    resumed = json.loads(part.read_text())
    assert resumed["gains"] == whole["gains"]
    assert resumed["optimiser"]["resumed_from_iteration"] == 5
    # --resume with no checkpoint: exit 2, nothing written.
    assert main([*args, "-o", str(tmp_path / "X.json"), "--resume"]) == 2
    assert not (tmp_path / "X.json").exists()
