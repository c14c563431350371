"""The exported MJCF, stepped by MuJoCo itself, reproduces recordings as diffsim's replay does.

`diffsim export MODEL.json -o JOINT.xml` on three kinds of trial; MuJoCo's run (`mj_step` in a
numpy loop, benchmarks/_mujoco_replay.py: no diffsim code) and diffsim's replay are each
compared with the recording. Both errors are printed (`pytest -s`); benchmarks/RESULTS.md
("Export to MuJoCo") has the same figures from `benchmarks/export_mujoco.py`.

- free swing: the shipped pendulum after its 0.72 s release window, fitted with Coulomb
  friction (`diffsim identify recordings/free_swing.mcap --window 0.72: --friction coulomb`;
  its values are written here so the test does not refit);
- chirp: a synthetic open-loop torque chirp (`diffsim simulate --trial chirp`) of a geared
  joint with gravity; the recorded torque is played into MuJoCo's actuator;
- closed loop: the shipped EMPS trial. EMPS integrates its force, so an open-loop replay of
  the recorded force drifts; the cascade controller is closed around MuJoCo instead.
"""

import importlib.util
import json
import shlex
from pathlib import Path

import jax
import numpy as np
import pytest

import diffsim
from diffsim._cli import main

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location(
    "_mujoco_replay", ROOT / "benchmarks" / "_mujoco_replay.py"
)
replay = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(replay)

# diffsim identify recordings/free_swing.mcap --window 0.72: --friction coulomb (at 4b0db2c)
SWING = {
    "version": 1, "joint": "rotary", "friction": "coulomb",
    "parameters": {
        "inertia": {"value": 1.0, "unit": "kg m^2", "std": 0.0, "fixed": True},
        "damping": {"value": 0.26179239437016544, "unit": "N m s/rad", "std": 0.016987},
        "coulomb": {"value": 1.745036370517184, "unit": "N m", "std": 0.13633},
        "gravity": {"value": 120.26106994150008, "unit": "N m", "std": 0.045438},
        "gravity_angle": {"value": 0.005574382662880608, "unit": "rad", "std": 0.00041722},
    },
    "trials": [{"name": "free_swing_01", "initial_position": 1.7238532505149973,
                "initial_velocity": -0.38668440633389334}],
}  # fmt: skip
SWING_WINDOW = 720  # samples: the release, 0.72 s at 1 kHz

# diffsim identify recordings/emps.mcap --friction coulomb (at 4b0db2c)
EMPS = {
    "version": 1, "joint": "prismatic", "friction": "coulomb",
    "parameters": {
        "inertia": {"value": 95.20230425818, "unit": "kg"},
        "damping": {"value": 207.5917741516, "unit": "N s/m"},
        "coulomb": {"value": 20.07367624587, "unit": "N"},
        "offset": {"value": -3.166722455869, "unit": "N"},
    },
    "controller": {"type": "cascade", "kp": 160.18, "kv": 243.45, "drive_gain": 35.15065188,
                   "saturation": 10.0, "sample_rate": 1000.0160391346972},
    "trials": [{"name": "emps", "initial_position": 6.2981765566919245e-06,
                "initial_velocity": 0.005950453474911251}],
}  # fmt: skip

# A geared knee-like joint on a tilted axis: every drive term reflects into the MJCF.
CHIRP = {
    "version": 1, "joint": "rotary", "friction": "coulomb",
    "parameters": {n: {"value": v} for n, v in {
        "inertia": 0.05, "damping": 0.2, "coulomb": 0.15, "gravity": 1.2, "gravity_angle": 0.4,
        "gear_ratio": 6.0, "motor_inertia": 4e-4, "motor_damping": 2e-3, "motor_coulomb": 0.01,
    }.items()},
}  # fmt: skip


def _cli(command: str, capsys) -> str:
    code = main(shlex.split(command))
    out, err = capsys.readouterr()
    assert code == 0, err
    return err


def _export(document, tmp_path, capsys, name="model") -> tuple[str, diffsim.Model, str]:
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(document))
    err = _cli(f"export {path} -o {tmp_path / name}.xml", capsys)
    return (tmp_path / f"{name}.xml").read_text(), diffsim.load_model(path), err


def _report(what, mujoco_error, diffsim_error, unit):
    print(f"\n{what}: RMSE vs recording, MuJoCo {mujoco_error:.4g} {unit}, "
          f"diffsim replay {diffsim_error:.4g} {unit}")  # fmt: skip


def _diffsim(model, inputs):
    return np.asarray(jax.jit(diffsim.simulate)(model.joint, model.controller
                      or diffsim.controllers.Playback(), inputs).position)  # fmt: skip


def test_free_swing_mujoco_reproduces_recording_as_diffsim_does(tmp_path, capsys):
    xml, model, err = _export(SWING, tmp_path, capsys)
    assert "inertia was fixed" in err  # the torque scale is relative: said, not hidden
    measured = np.asarray(diffsim.read_recording(ROOT / "recordings" / "free_swing.mcap")
                          .trials[0]["position"])[SWING_WINDOW:]  # fmt: skip
    start = SWING["trials"][0]
    state = dict(
        initial_position=start["initial_position"], initial_velocity=start["initial_velocity"]
    )
    mujoco_q = replay.open_loop(xml, np.zeros(len(measured)), **state)
    diffsim_q = _diffsim(model, diffsim.trial_inputs(1e-3, length=len(measured), **state))
    mujoco_error, diffsim_error = replay.rmse(mujoco_q, measured), replay.rmse(diffsim_q, measured)
    _report("free swing (4.28 s)", mujoco_error, diffsim_error, "rad")
    # With its friction constraint stiffened (2 steps), MuJoCo runs the identified model: it
    # stays within 2e-4 rad of diffsim over 4.3 s of swing, a 40th of the fit's error.
    assert replay.rmse(mujoco_q, diffsim_q) < 2e-4
    assert mujoco_error == pytest.approx(diffsim_error, rel=0.05)


def test_chirp_mujoco_reproduces_recording_as_diffsim_does(tmp_path, capsys):
    xml, model, _ = _export(CHIRP, tmp_path, capsys)
    rec = tmp_path / "chirp.mcap"
    _cli(f"simulate --model {tmp_path / 'model.json'} --trial chirp --duration 3 --amplitude 0.4 "
         f"--f0 0.2 --f1 8 --noise 1e-4 --seed 3 -o {rec}", capsys)  # fmt: skip
    trial = diffsim.read_recording(rec).trials[0]
    measured, torque = np.asarray(trial["position"]), np.asarray(trial["torque"])
    mujoco_q = replay.open_loop(xml, torque, initial_position=0.0, initial_velocity=0.0)
    # From the true rest state (the recording's first two noisy samples would give diffsim a
    # wrong initial velocity), as MuJoCo starts.
    inputs = diffsim.trial_inputs(trial.sample_period, torque=torque)
    diffsim_q = _diffsim(model, inputs)
    mujoco_error, diffsim_error = replay.rmse(mujoco_q, measured), replay.rmse(diffsim_q, measured)
    _report("chirp (3 s)", mujoco_error, diffsim_error, "rad")
    assert np.ptp(measured) > 0.3  # it moved (through gravity, friction and the gear)
    print(f"chirp: MuJoCo vs diffsim {replay.rmse(mujoco_q, diffsim_q):.3g} rad")
    # Both at the sensor noise (1e-4 rad): every drive term (gear 6, reflected inertia,
    # damping and Coulomb, gravity at 0.4 rad) landed where MuJoCo applies it.
    assert diffsim_error < 1.2e-4 and mujoco_error < 1.05 * diffsim_error
    assert replay.rmse(mujoco_q, diffsim_q) < 3e-5


def test_emps_closed_loop_mujoco_reproduces_recording_as_diffsim_does(tmp_path, capsys):
    xml, model, _ = _export(EMPS, tmp_path, capsys)
    trial = diffsim.read_recording(ROOT / "recordings" / "emps.mcap").trials[0]
    measured, reference = np.asarray(trial["position"]), np.asarray(trial["reference"])
    start = EMPS["trials"][0]
    state = dict(
        initial_position=start["initial_position"], initial_velocity=start["initial_velocity"]
    )
    gains = {k: v for k, v in EMPS["controller"].items() if k not in ("type", "sample_rate")}
    mujoco_q, _ = replay.cascade(
        xml, reference, sample_period=trial.sample_period, **gains, **state
    )
    inputs = diffsim.trial_inputs(trial.sample_period, reference=reference, **state)
    diffsim_q = _diffsim(model, inputs)
    mujoco_error, diffsim_error = replay.rmse(mujoco_q, measured), replay.rmse(diffsim_q, measured)
    _report("EMPS closed loop (24.8 s)", mujoco_error, diffsim_error, "m")
    assert diffsim_error < 3e-6 and mujoco_error < 2 * diffsim_error  # of a 0.25 m stroke


def test_drive_limit_and_delay_act_in_mujoco_as_in_diffsim(tmp_path, capsys):
    """A torque chirp twice the drive's limit, through a 3-sample delay: MuJoCo's ctrlrange
    (limit / gear) and actuator delay (3 ticks, its history buffer) against diffsim's loop."""
    document = json.loads(json.dumps(CHIRP))
    document["parameters"]["torque_limit"] = {"value": 0.3}
    document["parameters"]["delay"] = {"value": 3}
    xml, model, _ = _export(document, tmp_path, capsys)
    inputs = diffsim.torque_chirp(duration=2.0, rate=1000.0, f0=0.5, f1=6.0, amplitude=0.6)
    torque = np.asarray(inputs.torque)
    mujoco_q = replay.open_loop(xml, torque, initial_position=0.0, initial_velocity=0.0)
    diffsim_q = _diffsim(model, inputs)
    undelayed = json.loads(json.dumps(document))
    del undelayed["parameters"]["delay"]
    xml_undelayed, _, _ = _export(undelayed, tmp_path, capsys, name="undelayed")
    late = replay.rmse(replay.open_loop(xml_undelayed, torque, initial_position=0.0,
                                        initial_velocity=0.0), diffsim_q)  # fmt: skip
    error = replay.rmse(mujoco_q, diffsim_q)
    print(f"\ndrive: MuJoCo vs diffsim {error:.3g} rad (without the delay {late:.3g} rad)")
    assert np.ptp(diffsim_q) > 0.2 and error < 3e-5 and late > 30 * error


def test_frictionloss_creeps_where_coulomb_holds(tmp_path, capsys):
    """MuJoCo's dry friction is a soft constraint: under a load at 90 % of it, the exported
    joint creeps (its time constant 2 steps keeps that to ~6e-5 rad in 1 s; MuJoCo's default
    0.02 s lets it move 100 times as far); diffsim's exact Coulomb friction holds it still."""
    document = {"version": 1, "joint": "rotary", "friction": "coulomb",
                "parameters": {"inertia": {"value": 0.05}, "coulomb": {"value": 0.3}}}  # fmt: skip
    xml, model, _ = _export(document, tmp_path, capsys)
    load = np.full(1000, 0.9 * 0.3)
    held = _diffsim(model, diffsim.trial_inputs(1e-3, torque=load))
    crept = replay.open_loop(xml, load, initial_position=0.0, initial_velocity=0.0)
    print(f"\ncreep in 1 s at 90 % of Coulomb: MuJoCo {crept[-1]:.3g} rad, diffsim {held[-1]:.3g}")
    assert np.all(held == 0.0)
    assert 0 < crept[-1] < 1e-4


def test_hard_stops_hold_mujoco_where_they_hold_diffsim(tmp_path, capsys):
    """A chirp that drives the joint into its stops: MuJoCo's limit constraint (solref = the
    stops' stiffness and damping per unit inertia) stops it as deep as diffsim's spring."""
    parameters = dict(inertia=0.05, damping=0.1, coulomb=0.05, lower_limit=-0.2, upper_limit=0.2,
                      stop_stiffness=500.0, stop_damping=1.0)  # fmt: skip
    document = {"version": 1, "joint": "rotary", "friction": "coulomb",
                "parameters": {n: {"value": v} for n, v in parameters.items()}}  # fmt: skip
    xml, model, err = _export(document, tmp_path, capsys)
    assert "hard stops [-0.2, 0.2]" in err  # approximate: said
    inputs = diffsim.torque_chirp(duration=3.0, rate=1000.0, f0=0.3, f1=3.0, amplitude=2.0)
    diffsim_q = _diffsim(model, inputs)
    mujoco_q = replay.open_loop(xml, np.asarray(inputs.torque), initial_position=0.0,
                                initial_velocity=0.0)  # fmt: skip
    deepest = np.abs(diffsim_q).max()
    print(f"\nstops: deepest diffsim {deepest:.4g} rad, MuJoCo {np.abs(mujoco_q).max():.4g} rad; "
          f"RMSE between {replay.rmse(mujoco_q, diffsim_q):.3g} rad")  # fmt: skip
    assert deepest > 0.22  # it hit the stops (at 0.2 rad)
    assert np.abs(mujoco_q).max() == pytest.approx(deepest, rel=0.02)


@pytest.mark.slow
def test_free_swing_fitted_here_then_exported(tmp_path, capsys):
    """The free-swing check from a fresh fit (the CLI, from the shipped recording), not from
    the values written above."""
    model_path = tmp_path / "swing.json"
    _cli(f"identify {ROOT}/recordings/free_swing.mcap --window 0.72: --friction coulomb "
         f"-o {model_path}", capsys)  # fmt: skip
    _cli(f"export {model_path} -o {tmp_path}/swing.xml", capsys)
    model = diffsim.load_model(model_path)
    start = model.document["trials"][0]
    state = {k: start[k] for k in ("initial_position", "initial_velocity")}
    measured = np.asarray(diffsim.read_recording(ROOT / "recordings" / "free_swing.mcap")
                          .trials[0]["position"])[SWING_WINDOW:]  # fmt: skip
    mujoco_q = replay.open_loop(
        (tmp_path / "swing.xml").read_text(), np.zeros(len(measured)), **state
    )
    diffsim_q = _diffsim(model, diffsim.trial_inputs(1e-3, length=len(measured), **state))
    _report("free swing, fitted here", replay.rmse(mujoco_q, measured),
            replay.rmse(diffsim_q, measured), "rad")  # fmt: skip
    assert replay.rmse(mujoco_q, diffsim_q) < 2e-4
