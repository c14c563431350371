"""End to end: `diffsim passivity` and `diffsim tune` on a model file written here."""

import json

import numpy as np
import pytest

import diffsim
from diffsim._cli import main

B, INERTIA, PERIOD = 0.4169, 0.0696, 1e-3


@pytest.fixture
def model(tmp_path):
    joint = diffsim.Joint(inertia=INERTIA, damping=B)
    doc = diffsim.model_document(
        joint, controller=diffsim.controllers.PD(300.0, 0.1), sample_rate=1000.0
    )
    path = tmp_path / "MODEL.json"
    path.write_text(json.dumps(doc))
    return path


def test_passivity_json_and_plot(model, tmp_path, capsys):
    plot = tmp_path / "regions.png"
    args = ["passivity", str(model), "--rate", "1000", "--kp", "500", "--kd", "0.1"]
    assert main([*args, "--human-stiffness", "100,10000", "--json", "-o", str(plot)]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["kp_limit_passive"] == 2 * (B - 0.1) / PERIOD
    assert answer["passive"] is True and answer["stable"] is True
    assert set(answer["margins"]) == {"100", "10000"}
    assert 0 < answer["margins"]["100"]["spectral_radius"] < 1
    assert plot.read_bytes()[:4] == b"\x89PNG"
    # An existing plot is not replaced without --force; exit 2, a one-line message.
    assert main([*args, "-o", str(plot)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main([*args[:-4], "--kp", "700", "--kd", "0.1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["passive"] is False


def test_tune_with_a_posterior_writes_gains(model, tmp_path, capsys):
    rng = np.random.default_rng(0)
    posterior = tmp_path / "SAMPLES.npz"
    np.savez(
        posterior,
        samples=rng.normal([B, INERTIA], [0.02, 0.002], (64, 2)),
        names=["damping", "inertia"],
    )
    out = tmp_path / "GAINS.json"
    args = ["tune", str(model), "--rate", "1000", "--task", "track", "-o", str(out)]
    options = ["--duration", "0.4", "--substeps", "2", "--maxiter", "30", "--margin", "0.02"]
    assert main([*args, *options, "--posterior", str(posterior)]) == 0
    doc = json.loads(out.read_text())
    assert doc["version"] == 1 and doc["controller"] == "pd"
    assert doc["gains"]["kp"]["unit"] == "N m/rad" and doc["gains"]["kd"]["unit"] == "N m s/rad"
    assert doc["baseline"]["kp"]["value"] == 300.0  # the model's own controller
    kp, kd = doc["gains"]["kp"]["value"], doc["gains"]["kd"]["value"]
    assert kp * PERIOD / 2 + kd <= B - 0.02
    assert doc["robust"]["samples"] == 64 and doc["robust"]["fractions"]["passivity"] >= 0.99
    # Better than the baseline, or a warning saying why not (the model's K_p = 300 N m/rad
    # misses the 30 deg phase margin against K_h = 100 N m/rad on most samples).
    tuned, base = (
        doc["performance"]["mean_objective"],
        doc["baseline_performance"]["mean_objective"],
    )
    if tuned >= base:
        why = [w for w in doc["warnings"] if "above the baseline's" in w]
        assert why and "the baseline violates" in why[0], doc["warnings"]
        assert any(not c["ok"] for c in doc["baseline_constraints"].values())
    assert len(doc["traces"]["position_tuned"]) == len(doc["traces"]["time"])
    # Bad posterior: InputError naming the parameter and the sample; no output written.
    bad = tmp_path / "BAD.npz"
    samples = rng.normal([B, INERTIA], 0.001, (8, 2))
    samples[5, 0] = -1.0
    np.savez(bad, samples=samples, names=["damping", "inertia"])
    out2 = tmp_path / "G2.json"
    assert main([*args[:-1], str(out2), *options, "--posterior", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "'damping'" in err and "sample 5" in err and not out2.exists()


def test_a_flag_track_cannot_use_is_an_error_not_dropped(model, tmp_path, capsys):
    # --human-damping is walking's: track and impedance couple a pure spring, so a value there
    # would be ignored; it is refused before anything runs, naming the flag.
    out = tmp_path / "GAINS.json"
    args = ["tune", str(model), "--rate", "1000", "--task", "track", "-o", str(out)]
    assert main([*args, "--human-damping", "2"]) == 2
    err = capsys.readouterr().err
    assert "--human-damping 2" in err and "--task walking" in err and not out.exists()
    assert len(err.strip().splitlines()) == 1
