"""One model file, one walking knee: `diffsim simulate --trial walking --model M` and
`diffsim tune M --task walking` hand the leg the same joints (`diffsim.leg.knee_joints`, the
one mapping), read from the same file on disk through each command's own path. The walks
themselves are replaced by spies (each takes minutes); what is compared is what they get."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stderr, redirect_stdout

import equinox as eqx
import pytest

import diffsim
import diffsim.leg
import tune._walking_solve
from diffsim._cli import main


class _Walked(Exception):
    """Raised by the spies: the command got as far as walking."""


def _cli(*argv) -> tuple[int, str]:
    err = io.StringIO()
    with redirect_stdout(io.StringIO()), redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, err.getvalue()


def _model_file(tmp_path, friction="stribeck"):
    joint = diffsim.Joint(
        inertia=0.5, damping=0.6, coulomb=0.25, static=0.4, stribeck_velocity=0.05,
        offset=0.1, gravity=11.0, friction=friction,
        drive=diffsim.Drive(gear_ratio=22.0, motor_damping=1e-3),
    )  # fmt: skip
    names = ["inertia", "damping", "coulomb", "static", "stribeck_velocity", "offset", "gravity"]
    path = tmp_path / f"{friction}.json"
    document = diffsim.model_document(joint, names=names + ["gear_ratio", "motor_damping"])
    path.write_text(json.dumps(document))
    return path


def test_simulate_and_tune_walk_the_same_knee_from_one_model_file(tmp_path, monkeypatch):
    seen = {}

    def simulate_walking(*_, joints=None, **__):
        seen["simulate"] = joints
        raise _Walked

    def tune_walking(joints, *_):
        seen["tune"] = joints
        raise _Walked

    monkeypatch.setattr(diffsim.leg, "simulate_walking", simulate_walking)
    monkeypatch.setattr(tune._walking_solve, "tune_walking", tune_walking)
    model = _model_file(tmp_path)
    _cli("simulate", "--model", model, "--trial", "walking", "-o", tmp_path / "walk.mcap")
    _cli("tune", model, "--task", "walking", "-o", tmp_path / "gains.json")
    a, b = seen["simulate"], seen["tune"]
    assert bool(eqx.tree_equal(a, b))  # every field, the friction model too
    # What the file says reaches the knee; the links' inertia and gravity stay MuJoCo's.
    assert a.knee.friction == "stribeck"
    assert float(a.knee.damping) == 0.6 and float(a.knee.drive.motor_damping) == 1e-3
    assert float(a.knee.static) == 0.4 and float(a.knee.offset) == 0.1
    elery = diffsim.leg.elery_joints()
    assert float(a.knee.inertia) == float(elery.knee.inertia)
    assert float(a.knee.gravity) == float(elery.knee.gravity) == 0.0
    assert bool(eqx.tree_equal(a.ankle, elery.ankle))


@pytest.mark.parametrize("command", ["simulate", "tune"])
def test_both_commands_refuse_a_lugre_knee_in_one_line(tmp_path, command):
    model = _model_file(tmp_path, "lugre")
    if command == "simulate":
        argv = ["simulate", "--model", model, "--trial", "walking", "-o", tmp_path / "w.mcap"]
    else:
        argv = ["tune", model, "--task", "walking", "-o", tmp_path / "g.json"]
    code, err = _cli(*argv)
    assert code == 2 and err.count("\n") == 1, err
    assert "lugre" in err and "lugre.json" in err, err
