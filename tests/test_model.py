"""Model files: round trips through JSON, validation of non-physical values."""

import json

import numpy as np
import pytest

import diffsim as ds
from diffsim.documents.model import PARAMETER_NAMES


def test_round_trip_of_joint_and_controller(tmp_path):
    joint = ds.replace(
        ds.Joint(inertia=0.07, damping=0.4, coulomb=0.2, static=0.3, friction="stribeck"),
        gear_ratio=22.0,
        motor_inertia=1e-4,
        delay=2,
        upper_limit=1.8,
    )
    inner = ds.controllers.PD(kp=50.0, kd=1.0, velocity=ds.controllers.BackwardDifference(100.0))
    controller = ds.controllers.FrictionFeedforward(kf=0.2, inner=inner)
    document = ds.model_document(joint, controller=controller, sample_rate=500.0)
    path = tmp_path / "m.json"
    path.write_text(json.dumps(document))
    model = ds.load_model(path)
    assert model.sample_rate == 500.0
    assert model.joint.drive.delay == 2 and model.joint.friction == "stribeck"
    for name, value in ds.joint_parameters(joint).items():
        assert ds.joint_parameters(model.joint)[name] == pytest.approx(value), name
    assert float(model.controller.inner.velocity.cutoff) == 100.0
    assert ds.controller_spec(model.controller) == ds.controller_spec(controller)


def test_units_are_written_for_every_parameter():
    document = ds.model_document(ds.Joint(kind="prismatic"), names=PARAMETER_NAMES)
    units = {k: v["unit"] for k, v in document["parameters"].items()}
    assert units["inertia"] == "kg" and units["damping"] == "N s/m" and units["coulomb"] == "N"
    rotary = ds.model_document(ds.Joint(), names=["inertia", "stribeck_velocity"])["parameters"]
    assert rotary["inertia"]["unit"] == "kg m^2" and rotary["stribeck_velocity"]["unit"] == "rad/s"


@pytest.mark.parametrize(
    ("parameters", "message"),
    [
        ({"inertia": 0.0}, "'inertia'"),
        ({"inertia": 1.0, "damping": -0.1}, "'damping'"),
        ({"inertia": 1.0, "coulomb": float("inf")}, "'coulomb'"),
        ({"inertia": 1.0, "static": "big"}, "'static'"),
        ({"inertia": 1.0, "stribeck_velocity": 0.0}, "'stribeck_velocity'"),
        ({"inertia": 1.0, "viscosity": 1.0}, "'viscosity'"),
    ],
)
def test_non_physical_values_are_refused_by_name(parameters, message):
    document = {"version": 1, "parameters": {k: {"value": v} for k, v in parameters.items()}}
    with pytest.raises(ds.InputError, match=message):
        ds.parse_model(document, path="m.json")


def test_unreadable_files_name_the_file(tmp_path):
    bad = tmp_path / "broken.json"
    bad.write_text("{not json")
    with pytest.raises(ds.InputError, match="broken.json: not valid JSON"):
        ds.load_model(bad)
    with pytest.raises(ds.InputError, match="missing.json: no such file"):
        ds.load_model(tmp_path / "missing.json")


def test_torque_chirp_sweeps_linearly_in_frequency():
    inputs = ds.torque_chirp(duration=10.0, rate=1000.0, f0=1.0, f1=11.0, amplitude=2.0)
    torque = np.asarray(inputs.torque)
    assert np.max(np.abs(torque)) == pytest.approx(2.0, rel=1e-3)
    crossings = np.flatnonzero(np.diff(np.signbit(torque)))
    t = crossings / 1000.0
    frequency = 0.5 / np.diff(t)  # two zero crossings per period
    expected = 1.0 + (t[:-1] + t[1:]) / 2.0
    np.testing.assert_allclose(frequency, expected, rtol=0.02, atol=0.02)


def test_inputs_from_a_recorded_trial():
    t = np.arange(100) * 1e-3
    trial = ds.Trial(
        "swing",
        "free_swing",
        "rotary",
        t,
        {"position": ds.Channel(0.5 + 2.0 * t, "rad"), "torque": ds.Channel(np.ones(100), "N m")},
    )
    inputs = ds.inputs_from_trial(trial)
    assert inputs.sample_period == pytest.approx(1e-3)
    assert float(inputs.initial_position) == 0.5
    assert float(inputs.initial_velocity) == pytest.approx(2.0)
    np.testing.assert_array_equal(inputs.torque, np.ones(100))
    assert isinstance(ds.controller_from_trial(trial), ds.controllers.Playback)
