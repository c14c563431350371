"""`diffsim identify` end to end: recordings in, MODEL.json out, readable by load_model."""

import json

import jax
import numpy as np
import pytest

import diffsim as ds
from diffsim._cli import main
from diffsim._mcap import read_recording, write_recording
from identify import identify
from tests.conftest import ROOT

TRUTH = {"inertia": 0.07, "damping": 0.4, "coulomb": 0.3}


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 4 s torque chirp of a Coulomb joint, encoder and noise, as an MCAP recording."""
    joint = ds.Joint(**TRUTH, friction="coulomb")
    inputs = ds.torque_chirp(duration=4.0, f1=10.0, amplitude=1.0)
    trajectory = ds.simulate(
        joint,
        ds.controllers.Playback(),
        inputs,
        substeps=10,
        sensor=ds.Sensor.encoder(16384, noise_std=1e-4),
        key=jax.random.PRNGKey(0),
    )
    trial = ds.Trial(
        "chirp",
        "chirp",
        "rotary",
        np.asarray(inputs.time),
        {
            "position": ds.Channel(np.asarray(trajectory.measured_position), "rad"),
            "torque": ds.Channel(np.asarray(inputs.torque), "N m"),
        },
    )
    path = tmp_path_factory.mktemp("rec") / "chirp.mcap"
    write_recording(path, ds.Recording((trial,)))
    return path


@pytest.fixture(scope="module")
def model(recording, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "model.json"
    code = main(["identify", str(recording), "--friction", "coulomb", "-o", str(out)])
    assert code == 0
    return out


def test_writes_a_model_that_load_model_reads_with_the_truth_inside(model):
    loaded = ds.load_model(model)
    assert loaded.joint.friction == "coulomb"
    doc = json.loads(model.read_text())
    assert doc["version"] == 1 and doc["joint"] == "rotary"
    for name, truth in TRUTH.items():
        entry = doc["parameters"][name]
        assert entry["value"] == pytest.approx(truth, rel=0.03), name
        assert entry["unit"] == ds._units.parameter_unit(name, "rotary")
        lo, hi = entry["ci95"]
        assert lo < entry["value"] < hi and entry["std"] > 0
    k = len(doc["free"])
    assert np.allclose(np.diag(doc["correlation"]), 1.0) and len(doc["covariance"]) == k
    trial = doc["trials"][0]
    assert trial["name"] == "chirp" and trial["metrics"]["fit_percent"] > 99
    assert 0 <= trial["metrics"]["ljung_box"]["p_value"] <= 1
    assert doc["optimiser"]["iterations"] > 0 and doc["optimiser"]["status"]
    assert "chirp" in doc["frequency_response"]
    # A free run of the whole trial beside the segments; the verdict beside the status.
    run = trial["free_run"]
    assert run["rmse"] > 0 and run["fit_percent"] <= trial["metrics"]["fit_percent"] + 1e-9
    assert doc["adequacy"]["verdict"] and set(doc["adequacy"]["thresholds"]) == {
        "free_run_fit_percent", "residual_ratio", "substep_bias_std"}  # fmt: skip


def test_refuses_to_overwrite_without_force(recording, model, capsys):
    before = model.read_text()
    code = main(["identify", str(recording), "--friction", "coulomb", "-o", str(model)])
    assert code == 2
    assert "--force" in capsys.readouterr().err
    assert model.read_text() == before


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--fix", "inertia=abc"], "--fix 'inertia=abc'"),
        (["--fix", "mass=1"], "unknown parameter 'mass'"),
        (["--bounds", "damping=2:1"], "LO must be below HI"),
        (["--trial", "nope"], "--trial 'nope'"),
        (["--window", "2"], "--window '2' is not START:END"),
        (["--window", "3:1"], "START must be before END"),
        (["--window", "3.99:"], "keeps 10 of its 4000 samples"),
        (["--fix", "inertia=-1"], "--fix inertia=-1: parameter 'inertia': value -1.0 must be > 0"),
        (["--fix", "coulomb=-0.2"], "--fix coulomb=-0.2: parameter 'coulomb'"),
        (["--fix", "stribeck_velocity=0"], "stribeck_velocity': value 0.0 must be > 0"),
        (["--fix", "damping=inf"], "--fix 'damping=inf': the value is not finite"),
        (["--fix", "damping=1", "--fix", "damping=2"], "--fix damping is given twice"),
        (["--bounds", "static=-1:2"], "--bounds static=-1:2: static must be >= 0"),
        (["--bounds", "damping=0:inf"], "--bounds damping=0:inf: LO and HI must be finite"),
        (["--bounds", "damping=nan:1"], "LO and HI must be finite"),
        (["--bounds", "damping=1:1"], "--bounds damping=1:1: LO must be below HI"),
        (["--bounds", "damping=0:1", "--fix", "damping=0.5"], "both fixed and bounded"),
        (["--bounds", "mass=0:1"], "--bounds mass: unknown parameter 'mass'"),
        (["--start", "mass=1"], "--start mass: unknown parameter 'mass'"),
        (["--start", "damping=-1"], "--start damping=-1: "),
        (["--start", "damping=1", "--fix", "damping=1"], "--start damping=1: damping is fixed"),
        (["--start", "static=1"], "--start static: no parameter of the coulomb fit"),
        (["--multistart", "-1"], "--multistart -1: give a whole number"),
        (["--substeps", "0"], "--substeps 0: give a whole number >= 1"),
    ],
)
def test_bad_options_exit_2_naming_the_problem_and_write_nothing(
    recording, tmp_path, capsys, extra, message
):
    out = tmp_path / "model.json"
    code = main(["identify", str(recording), "--friction", "coulomb", "-o", str(out), *extra])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_identify_refuses_non_physical_fixed_values_before_fitting():
    # The API checks what the CLI checks, before any trial is read (none is given here).
    with pytest.raises(ds.InputError, match="^fix inertia=-1"):
        identify([], friction="viscous", fix={"inertia": -1.0})
    with pytest.raises(ds.InputError, match="^bounds damping=-1:1"):
        identify([], friction="viscous", bounds={"damping": (-1.0, 1.0)})


@pytest.mark.slow
def test_shipped_free_swing_from_its_first_maximum_fits_within_a_degree(tmp_path):
    # The recording's first 0.72 s (the release) loses a third of its energy in one
    # half-swing, unlike every later one: no friction model fits it, so fit from sample 721.
    path = ROOT / "recordings" / "free_swing.mcap"
    if not path.exists():
        pytest.skip("recordings/free_swing.mcap not built yet")
    out = tmp_path / "swing.json"
    args = ["identify", str(path), "--friction", "coulomb", "--window", "0.72:", "-o", str(out)]
    assert main(args) == 0
    doc = json.loads(out.read_text())
    assert doc["parameters"]["inertia"] == {**doc["parameters"]["inertia"], "value": 1.0}
    assert any("inertia is fixed to 1" in n for n in doc["notes"])
    p = doc["parameters"]
    assert p["gravity"]["value"] == pytest.approx(120.27, rel=0.01)  # the lead's single shooting
    assert 0 < p["damping"]["value"] < 0.5 and 0 < p["coulomb"]["value"] < 3
    assert doc["trials"][0]["samples"] == len(read_recording(path).trials[0].time) - 720
    assert doc["trials"][0]["metrics"]["rmse"] < np.deg2rad(1.0)


@pytest.mark.slow
def test_shipped_emps_replays_within_0_05_percent(tmp_path):
    path = ROOT / "recordings" / "emps.mcap"
    if not path.exists():
        pytest.skip("recordings/emps.mcap not built yet")
    out = tmp_path / "emps.json"
    assert main(["identify", str(path), "--friction", "coulomb", "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    p = {n: e["value"] for n, e in doc["parameters"].items()}
    assert p["inertia"] == pytest.approx(95.1089, rel=0.01)
    assert p["damping"] == pytest.approx(203.5034, rel=0.02)
    assert p["coulomb"] == pytest.approx(20.3935, rel=0.03)
    assert p["offset"] == pytest.approx(-3.1648, abs=0.2)
    assert doc["controller"]["type"] == "cascade"
    # Replay the closed loop with the identified model and the copied controller.
    model = ds.load_model(out)
    trial = read_recording(path).trials[0]
    inputs = ds.inputs_from_trial(trial)
    trajectory = ds.simulate(model.joint, model.controller, inputs, substeps=10)
    q = trial["position"]
    assert np.linalg.norm(np.asarray(trajectory.position) - q) / np.linalg.norm(q) < 5e-4


def test_delay_option_fits_and_reports_a_per_trial_delay(recording, tmp_path):
    # The module's chirp has no delay: the fitted one is within a fraction of a sample of 0,
    # and the joint stays where the fit without --delay puts it.
    out = tmp_path / "m.json"
    assert (
        main(["identify", str(recording), "--friction", "coulomb", "--delay", "-o", str(out)]) == 0
    )
    document = json.loads(out.read_text())
    assert abs(document["trials"][0]["delay"]) < 5e-5  # 1 ms samples
    for name, value in TRUTH.items():
        assert document["parameters"][name]["value"] == pytest.approx(value, rel=0.01)
    bad = ["identify", str(recording), "--friction", "coulomb", "--delay", "--bootstrap", "4"]
    assert main([*bad, "-o", str(tmp_path / "b.json")]) == 2
    assert not (tmp_path / "b.json").exists()


def test_simulated_trials_say_whether_gravity_acted():
    # A chirp of a joint with a gravity term is simulated with it; identify takes a chirp to be
    # horizontal unless the metadata says otherwise, so the recording must say it (a knee
    # model with gravity once gave a 49 % chirp fit).
    from identify import trial_data

    for gravity, expected in ((2.0, True), (0.0, False)):
        model = ds.Model(
            ds.Joint(**TRUTH, gravity=gravity, friction="coulomb"), None, 1000.0, ds.Sensor(), {}
        )
        trial = ds.synthetic_recording(model, ["chirp"], options={"duration": 0.5}).trials[0]
        assert trial.metadata["gravity"] is expected
        assert trial_data(trial).gravity is expected
