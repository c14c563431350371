"""Logs into recordings: the shipped EMPS and pendulum imports, text layouts, bad input."""

import math
import warnings

import numpy as np
import pytest
import scipy.io

from diffsim._errors import InputError
from diffsim._importers import DegreesWarning, import_log, parse_channel

EMPS = ["time=t", "position=qm", "reference=qg", "torque=vir*gtau"]


def _one(recording):
    (trial,) = recording.trials
    return trial


def test_emps_is_a_prismatic_closed_loop_with_force_from_volts(emps_mat):
    trial = _one(import_log(emps_mat, kind="closed_loop", joint="prismatic", channels=EMPS))
    raw = scipy.io.loadmat(emps_mat)
    assert trial.time.size == 24841 and trial.joint == "prismatic"
    assert np.array_equal(trial.time, raw["t"].ravel())
    assert np.array_equal(trial["position"], raw["qm"].ravel())
    assert np.array_equal(trial["torque"], raw["vir"].ravel() * raw["gtau"].item())
    assert {r: c.unit for r, c in trial.channels.items()} == {
        "position": "m",
        "reference": "m",
        "torque": "N",
    }
    assert trial.metadata["constants"] == pytest.approx(
        {"gtau": 35.15065188, "kp": 160.18, "kv": 243.45}
    )
    assert trial.metadata["scales"] == {"torque": raw["gtau"].item()}
    assert trial.metadata["source"] == "DATA_EMPS.mat" and trial.metadata["channels"] == EMPS
    assert trial.name == "DATA_EMPS"
    assert 1000 == pytest.approx(trial.sample_rate, rel=1e-4)


def test_pendulum_degrees_become_radians_on_a_1khz_clock(pendulum_txt):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the degrees unit is given: no warning
        trial = _one(
            import_log(
                pendulum_txt, kind="free_swing", skip_rows=2, rate=1000, channels=["position=0:deg"]
            )
        )
    degrees = np.loadtxt(pendulum_txt, skiprows=2)
    assert trial.time.size == degrees.size == 5000
    assert np.array_equal(trial["position"], degrees * (math.pi / 180))
    assert trial["position"][0] == pytest.approx(-90.36 * math.pi / 180)
    assert np.array_equal(trial.time, np.arange(5000) / 1000)
    assert trial.channels["position"].unit == "rad" and trial.joint == "rotary"
    assert trial.metadata["rate"] == 1000.0


def test_pendulum_degrees_taken_as_rad_give_a_warning(pendulum_txt):
    with pytest.warns(DegreesWarning, match="position=0:deg"):
        import_log(pendulum_txt, kind="free_swing", skip_rows=2, rate=1000, channels=["position=0"])


def test_encoder_degree_steps_taken_as_rad_give_a_warning(tmp_path):
    path = tmp_path / "steps.txt"
    path.write_text("\n".join(str(round(k * 0.09, 2)) for k in [0, 1, 3, 2, 6, 10]))
    with pytest.warns(DegreesWarning, match="steps of 0.09"):
        import_log(path, kind="step", rate=100, channels=["position=0"])


def test_genuine_radians_give_no_warning(tmp_path):
    path = tmp_path / "rad.txt"
    path.write_text("\n".join(repr(math.sin(k / 10)) for k in range(100)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        import_log(path, kind="step", rate=100, channels=["position=0"])


ROWS = [[0.0, 0.5, -1.25], [0.001, 0.625, 1e-3], [0.002, 0.75, 3.0]]


@pytest.mark.parametrize("delimiter", [",", "\t", ";", " ", "   "])
@pytest.mark.parametrize("header", [True, False])
def test_text_layouts(tmp_path, delimiter, header):
    lines = [delimiter.join(["time", "angle", "tau"])] if header else []
    lines += [delimiter.join(repr(v) for v in row) for row in ROWS]
    path = tmp_path / "log.csv"
    path.write_text("\n".join(lines) + "\n\n")
    by = ("time", "angle", "tau") if header else ("0", "1", "2")
    trial = _one(
        import_log(
            path,
            kind="step",
            joint="prismatic",
            channels=[f"time={by[0]}", f"position={by[1]}:mm", f"torque={by[2]}*2"],
        )
    )
    table = np.array(ROWS)
    assert np.array_equal(trial.time, table[:, 0])
    assert np.array_equal(trial["position"], table[:, 1] * 1e-3)
    assert np.array_equal(trial["torque"], table[:, 2] * 2)
    assert trial.metadata["scales"] == {"torque": 2.0}


def test_columns_by_index_in_a_file_with_a_header(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("t,q\n0,1\n1,2\n")
    assert _one(import_log(path, kind="step", channels=["time=0", "position=1"]))[
        "position"
    ].tolist() == [1, 2]


def test_mat_scale_by_number_and_stored_constants(tmp_path):
    path = tmp_path / "log.mat"
    scipy.io.savemat(path, {"u": np.array([1.0, 2.0, 3.0]), "k": 4.0, "name": "rig"})
    trial = _one(import_log(path, kind="step", rate=10, channels=["voltage=u*0.5", "current=u*k"]))
    assert trial["voltage"].tolist() == [0.5, 1.0, 1.5]
    assert trial["current"].tolist() == [4.0, 8.0, 12.0]
    assert trial.metadata["constants"] == {"k": 4.0}  # strings are not constants
    assert np.allclose(trial.time, [0.0, 0.1, 0.2])


def test_channel_spec_parsing():
    spec = parse_channel("torque=vir*gtau:N", joint="prismatic")
    assert (spec.role, spec.source, spec.scale, spec.unit) == ("torque", "vir", "gtau", "N")
    assert parse_channel("velocity=3:deg/s").unit == "deg/s"


def _refused(path, **kwargs):
    kwargs = {"kind": "step", **kwargs}
    with pytest.raises(InputError) as e:
        import_log(path, **kwargs)
    message = str(e.value)
    assert "\n" not in message
    return message


@pytest.fixture
def csv(tmp_path):
    def write(text, name="log.csv"):
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


@pytest.mark.parametrize(
    ("cell", "why"),
    [
        ("abc", "'abc' is not a number"),
        ("nan", "'nan' is not finite"),
        ("-inf", "'-inf' is not finite"),
    ],
)
def test_a_bad_cell_is_named_by_file_column_and_line(csv, cell, why):
    path = csv(f"time,q\n0,1\n1,2\n2,{cell}\n3,4\n")
    message = _refused(path, channels=["time=time", "position=q"])
    assert message == f"{path}: column 1 ('q'), line 4: {why}"


def test_pendulum_without_skipping_its_header_lines(pendulum_txt):
    # Line 2, "90, 1000, 5", parses as numbers: the row widths must give it away.
    message = _refused(pendulum_txt, rate=1000, channels=["position=0:deg"])
    assert message.startswith(f"{pendulum_txt}: line 3: 1 column(s), but line 2 has 3")


def test_time_must_strictly_increase(csv):
    path = csv("0,1\n0.1,1\n0.2,1\n0.2,1\n0.3,1\n")
    message = _refused(path, channels=["time=0", "position=1"])
    assert f"{path}: column 0, line 4: time 0.2 s does not strictly increase" in message


def test_time_must_strictly_increase_in_mat_files(tmp_path):
    path = tmp_path / "log.mat"
    scipy.io.savemat(path, {"t": np.array([0.0, 1.0, 0.5]), "q": np.zeros(3)})
    assert "variable 't', sample 2" in _refused(path, channels=["time=t", "position=q"])


def test_missing_column_or_variable(csv, tmp_path):
    path = csv("time,q\n0,1\n1,2\n")
    assert "no column 'x' (columns: time, q)" in _refused(
        path, channels=["time=time", "position=x"]
    )
    headless = csv("0,1\n1,2\n", "headless.csv")
    assert "no header row" in _refused(headless, channels=["time=0", "position=q"])
    mat = tmp_path / "log.mat"
    scipy.io.savemat(mat, {"t": np.arange(3.0)})
    assert f"{mat}: no variable 'qm'" in _refused(mat, channels=["time=t", "position=qm"])


def test_rows_of_different_widths_and_a_column_beyond_them(csv):
    assert "line 2: 1 column(s), but line 1 has 2" in _refused(
        csv("0,1\n1\n2,3\n"), channels=["time=0", "position=1"]
    )
    path = csv("0,1\n1,2\n", "narrow.csv")
    assert f"{path}: column 5, line 1: the row has only 2 column(s)" in _refused(
        path, channels=["time=0", "position=5"]
    )


def test_channels_of_different_lengths(tmp_path):
    path = tmp_path / "log.mat"
    scipy.io.savemat(path, {"t": np.arange(5.0), "q": np.zeros(4)})
    message = _refused(path, channels=["time=t", "position=q"])
    assert "position (variable 'q') has 4 samples, time (variable 't') has 5" in message


@pytest.mark.parametrize(
    ("channel", "why"),
    [
        ("position=1:furlong", "unknown unit 'furlong'"),
        ("position=1:N", "N is not a unit of position for a rotary joint"),
        ("angle=1", "unknown role 'angle'"),
        ("position", "is not ROLE=SOURCE[*SCALE][:UNIT]"),
        ("position=", "is not ROLE=SOURCE[*SCALE][:UNIT]"),
        ("position=1*gain", "scale 'gain' is not a number"),
        ("position=1*inf", "scale 'inf' is not finite"),
    ],
)
def test_bad_channel_specs(csv, channel, why):
    assert why in _refused(csv("0,1\n1,2\n"), channels=["time=0", channel])


def test_empty_and_header_only_files(csv):
    assert "no data" in _refused(csv(""), rate=1, channels=["position=0"])
    assert "no data" in _refused(csv("a,b\n\n", "h.csv"), rate=1, channels=["position=0"])
    assert "no data" in _refused(
        csv("1\n2\n", "s.csv"), skip_rows=5, rate=1, channels=["position=0"]
    )


def test_no_time_source_or_two_of_them(csv):
    path = csv("0,1\n1,2\n")
    assert "no time" in _refused(path, channels=["position=1"])
    assert "not both" in _refused(path, rate=10, channels=["time=0", "position=1"])


def test_not_a_mat_file_and_no_such_file(tmp_path):
    path = tmp_path / "fake.mat"
    path.write_text("hello")
    assert str(path) in _refused(path, channels=["time=t", "position=q"])
    assert "no such file" in _refused(tmp_path / "absent.csv", rate=1, channels=["position=0"])


def test_unknown_kind_and_joint(csv):
    path = csv("0,1\n1,2\n")
    assert "unknown trial kind 'swing'" in _refused(
        path, kind="swing", channels=["time=0", "position=1"]
    )
    assert "unknown joint 'ball'" in _refused(path, joint="ball", channels=["time=0", "position=1"])


def test_a_scale_that_overflows_is_refused(csv):
    path = csv("0,1\n1,1e308\n")
    message = _refused(path, channels=["time=0", "torque=1*1e10"])
    assert message == f"{path}: column 1, line 2: torque=1*1e10 gives inf (overflow)"
