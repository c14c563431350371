"""MAT columns and struct fields, opensourceleg CSV logs, `#` header lines, `--gravity`, and
closed-loop logs without their controller: `diffsim import` end to end (no fits here)."""

import math
import re
import shlex

import numpy as np
import pytest

from diffsim._cli import main
from diffsim._mcap import read_recording
from identify._data import trial_data

from . import make_logs


def _run(command, capsys):
    code = main(shlex.split(command))
    out, err = capsys.readouterr()
    return code, out, err


T = np.arange(500) / 500.0
Q_DEG = 30 * np.sin(2 * np.pi * T)
TAU = 0.2 * np.cos(2 * np.pi * T)


@pytest.fixture
def mat_file(tmp_path):
    path = tmp_path / "rig.mat"
    q2 = -Q_DEG
    make_logs.write_mat(
        path, data=np.column_stack([T, Q_DEG, TAU]), log={"t": T, "q": np.column_stack([Q_DEG, q2])}
    )
    return path


def test_mat_columns_of_a_2d_variable(mat_file, tmp_path, capsys):
    out = tmp_path / "o.mcap"
    command = (
        f"import {mat_file} -o {out} --kind sine --channel time=data[0] "
        "--channel position=data[1]:deg --channel torque=data[2]"
    )
    code, _, err = _run(command, capsys)
    assert code == 0, err
    (trial,) = read_recording(out).trials
    assert np.array_equal(trial.time, T)
    assert np.array_equal(trial["position"], Q_DEG * (math.pi / 180))
    assert np.array_equal(trial["torque"], TAU)


def test_mat_struct_fields_with_a_column(mat_file, tmp_path, capsys):
    out = tmp_path / "o.mcap"
    command = f"import {mat_file} -o {out} --kind sine --channel time=log.t --channel position=log.q[1]:deg"
    assert _run(command, capsys)[0] == 0
    (trial,) = read_recording(out).trials
    assert np.array_equal(trial["position"], -Q_DEG * (math.pi / 180))


@pytest.mark.parametrize(
    "channel, fragments",
    [
        ("position=data[3]", ["'data[3]'", "column 3 is out of range", "'data' is 500 x 3", "columns 0 to 2"]),
        ("position=data", ["variable 'data' has shape (500, 3)", "pick a column, data[0] .. data[2]"]),
        ("position=log.x[0]", ["'log' has no field 'x'", "fields: t, q"]),
    ],
)  # fmt: skip
def test_bad_mat_sources_exit_2_naming_the_variable(mat_file, tmp_path, capsys, channel, fragments):
    out = tmp_path / "o.mcap"
    code, _, err = _run(
        f"import {mat_file} -o {out} --kind sine --rate 500 --channel {channel}", capsys
    )
    assert code == 2 and err.count("\n") == 1 and str(mat_file) in err, err
    for fragment in fragments:
        assert fragment in err, err
    assert not out.exists()


# opensourceleg (neurobionics/opensourceleg): its Logger writes one CSV column per
# `track_variable(getter, name)`, the header being the names given; the actuator's properties
# are in its units: DephyActuator.motor_position and joint_position [rad], motor_velocity
# [rad/s] (the actpack's deg/s times RAD_PER_DEG), motor_current [mA], motor_voltage [mV]
# (opensourceleg/actuators/dephy.py). Joint torque = current x NM_PER_AMP (0.1133 N m/A,
# MotorConstants) x gear ratio (9 on the OSL knee in its tutorials).
OSL_TORQUE_SCALE = 0.1133e-3 * 9  # N m per mA at the joint


def test_an_opensourceleg_log_imports_with_its_units_converted(tmp_path, capsys):
    t = np.arange(1000) / 1000
    joint = 0.4 * np.sin(2 * np.pi * t)
    current = 800 * np.cos(2 * np.pi * t)  # mA
    columns = [
        t,
        9 * joint,
        9 * 2 * np.pi * 0.4 * np.cos(2 * np.pi * t),
        current,
        joint,
        12000 + 0 * t,
    ]
    header = ["time", "motor_position", "motor_velocity", "Motor Current", "joint_position", "motor_voltage"]  # fmt: skip
    log = tmp_path / "osl_log.csv"
    make_logs.write_csv(log, header, columns)
    out = tmp_path / "osl.mcap"
    command = (
        f"import {log} -o {out} --kind sine --channel time=time --channel position=joint_position "
        f"--channel 'torque=Motor Current*{OSL_TORQUE_SCALE!r}:N m' "
        "--channel velocity=motor_velocity*0.1111111111111111 --channel voltage=motor_voltage*0.001"
    )
    code, _, err = _run(command, capsys)
    assert code == 0, err
    (trial,) = read_recording(out).trials
    assert np.allclose(trial["position"], joint, rtol=0, atol=1e-15)
    assert np.allclose(trial["torque"], current * 0.1133e-3 * 9, rtol=1e-15)
    assert np.allclose(trial["velocity"], 2 * np.pi * 0.4 * np.cos(2 * np.pi * t), atol=1e-12)
    assert np.allclose(trial["voltage"], 12.0)
    # identify says the velocity and voltage it was given are not fitted, rather than drop them.
    notes = trial_data(trial).notes
    assert any("channel 'velocity' is not used by the fit" in n for n in notes)
    assert any("channel 'voltage' is not used by the fit" in n for n in notes)


def test_hash_header_lines_are_skipped_and_a_jittered_clock_is_reported(tmp_path, capsys):
    t = make_logs.jittered_times(500, 2.0, 0.012)
    log = tmp_path / "jitter.csv"
    comments = ["rig: bench pendulum", "firmware 1.2, 500 Hz loop"]
    make_logs.write_csv(log, ["t", "q"], [t, 0.1 * np.sin(3 * t)], comments=comments)
    out = tmp_path / "j.mcap"
    code, _, err = _run(
        f"import {log} -o {out} --kind sine --channel time=t --channel position=q", capsys
    )
    assert code == 0, err
    # 1.2 % rms per tick is 1.2 sqrt(2) = 1.70 % rms on the spacing of two ticks; from 999
    # spacings (neighbours correlated) the estimate's spread is some 3 %: 10 % is 3 sigma.
    said = re.search(r"the clock jitters: its spacing varies by ([0-9.]+) % rms", err)
    assert said and float(said[1]) == pytest.approx(1.2 * math.sqrt(2), rel=0.1), err
    code, stdout, _ = _run(f"inspect {out}", capsys)
    assert f"jitter {said[1]} % rms" in stdout
    (trial,) = read_recording(out).trials
    assert trial.time.size == 1000 and np.array_equal(trial.time, t)


def test_gravity_flag_is_stored_and_honoured(tmp_path, capsys):
    log = tmp_path / "p.csv"
    make_logs.write_csv(log, ["t", "q", "u"], [T, 0.1 * np.sin(T), TAU])
    for flag, kind, expected in (("on", "sine", True), ("off", "free_swing", False), (None, "sine", False)):  # fmt: skip
        out = tmp_path / f"{flag}.mcap"
        extra = f" --gravity {flag}" if flag else ""
        command = f"import {log} -o {out} --kind {kind} --channel time=t --channel position=q --channel torque=u{extra}"  # fmt: skip
        assert _run(command, capsys)[0] == 0
        (trial,) = read_recording(out).trials
        assert ("gravity" in trial.metadata) == (flag is not None)
        assert trial_data(trial).gravity is expected


def test_closed_loop_without_controller_is_warned_at_import_and_fit(emps_mat, tmp_path, capsys):
    out = tmp_path / "emps.mcap"
    command = (
        f"import {emps_mat} -o {out} --kind closed_loop --joint prismatic --channel time=t "
        "--channel position=qm --channel reference=qg --channel torque=vir*gtau"
    )
    code, _, err = _run(command, capsys)
    assert code == 0 and "closed_loop log without --controller" in err
    (trial,) = read_recording(out).trials
    (note,) = trial_data(trial).notes
    assert "names no controller" in note and "diffsim import --controller" in note
    # With its controller (README's import, as recordings/emps.mcap was made), nothing to say.
    (shipped,) = read_recording("recordings/emps.mcap").trials
    assert trial_data(shipped).notes == ()
