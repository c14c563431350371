"""`diffsim simulate` end to end: synthetic trials through the sensor, replay of a real log."""

import json

import numpy as np
import pytest

from diffsim._cli import main
from diffsim._mcap import read_recording

from .conftest import ROOT

STRIBECK = {
    "version": 1,
    "joint": "rotary",
    "friction": "stribeck",
    "parameters": {
        "inertia": {"value": 0.07, "unit": "kg m^2"},
        "damping": {"value": 0.4},
        "coulomb": {"value": 0.3},
        "static": {"value": 0.5},
        "stribeck_velocity": {"value": 0.05},
        "gravity": {"value": 2.0},
    },
}


@pytest.fixture
def model(tmp_path):
    path = tmp_path / "model.json"
    path.write_text(json.dumps(STRIBECK))
    return path


def test_synthetic_chirp_and_free_swing_are_quantised(model, tmp_path):
    out = tmp_path / "syn.mcap"
    args = ["simulate", "--model", str(model), "--trial", "chirp", "--trial", "free_swing"]
    assert main(args + ["--duration", "2", "--counts", "4000", "-o", str(out)]) == 0
    recording = read_recording(out)
    assert [t.name for t in recording.trials] == ["chirp", "free_swing"]
    chirp, swing = recording.trials
    assert chirp.kind == "chirp" and chirp.sample_rate == pytest.approx(1000.0)
    counts = np.asarray(swing["position"]) / (2 * np.pi / 4000)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.ptp(chirp["torque"]) > 0 and not np.any(swing["torque"])
    assert swing.metadata["truth"]["static"]["value"] == 0.5


def test_noise_follows_the_seed(model, tmp_path):
    def run(seed, name):
        out = tmp_path / name
        main(
            [
                "simulate",
                "--model",
                str(model),
                "--trial",
                "sine",
                "--duration",
                "0.5",
                "--noise",
                "1e-3",
                "--seed",
                str(seed),
                "-o",
                str(out),
            ]
        )
        return read_recording(out).trials[0]["position"]

    a, b, c = run(1, "a.mcap"), run(1, "b.mcap"), run(2, "c.mcap")
    np.testing.assert_array_equal(a, b)
    assert 0.5e-3 < np.std(a - c) / np.sqrt(2) < 2e-3


def test_replay_of_emps_with_the_published_model(tmp_path, capsys):
    recording = ROOT / "recordings" / "emps.mcap"
    model = tmp_path / "emps.json"
    values = dict(inertia=95.1089, damping=203.5034, coulomb=20.3935, offset=-3.1648)
    model.write_text(
        json.dumps(
            {
                "version": 1,
                "joint": "prismatic",
                "friction": "coulomb",
                "parameters": {k: {"value": v} for k, v in values.items()},
            }
        )
    )
    out = tmp_path / "replay.mcap"
    assert (
        main(["simulate", "--model", str(model), "--replay", str(recording), "-o", str(out)]) == 0
    )
    replayed = read_recording(out).trials[0]
    assert replayed.metadata["relative_error"] < 1e-3
    assert "relative position error" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["parameters"]["inertia"].update(value=-1.0), "'inertia'"),
        (lambda d: d["parameters"]["damping"].update(value=float("nan")), "'damping'"),
        (lambda d: d.update(version=7), "version"),
        (lambda d: d["parameters"].update(mass={"value": 1.0}), "'mass'"),
    ],
)
def test_bad_model_exits_2_and_writes_nothing(tmp_path, capsys, change, message):
    document = json.loads(json.dumps(STRIBECK))
    change(document)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(document).replace("NaN", "NaN"))
    out = tmp_path / "out.mcap"
    assert main(["simulate", "--model", str(path), "--trial", "chirp", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "bad.json" in err[0]
    assert not out.exists()


def test_existing_output_needs_force(model, tmp_path):
    out = tmp_path / "o.mcap"
    out.write_bytes(b"keep")
    args = [
        "simulate",
        "--model",
        str(model),
        "--trial",
        "step",
        "--duration",
        "0.2",
        "-o",
        str(out),
    ]
    assert main(args) == 2
    assert out.read_bytes() == b"keep"
    assert main(args + ["--force"]) == 0
    assert read_recording(out).trials[0].kind == "step"
