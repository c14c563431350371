"""ROS 2 bags: `diffsim import BAG.mcap` and `diffsim inspect BAG.mcap` end to end, on a bag
written by mcap-ros2-support's own writer (tests/make_ros2_bag.py)."""

import json
import shlex

import numpy as np
import pytest

from diffsim._cli import main
from diffsim._mcap import read_recording

from . import make_ros2_bag as bag


@pytest.fixture(scope="module")
def bag_file(tmp_path_factory):
    return bag.write_bag(tmp_path_factory.mktemp("bag") / "knee.mcap")


def _run(command, capsys):
    code = main(shlex.split(command))
    out, err = capsys.readouterr()
    return code, out, err


def _import(src, out, *channels, extra=""):
    specs = " ".join(f"--channel '{c}'" for c in channels)
    return f"import {src} -o {out} --kind sine {specs} {extra}"


def test_joint_state_by_name_and_current_with_scale(bag_file, tmp_path, capsys):
    out = tmp_path / "knee.mcap"
    command = _import(
        bag_file, out, "position=/joint_states.position[knee]",
        "torque=/motor/current.data*0.0906:N m",
    )  # fmt: skip
    code, stdout, err = _run(command, capsys)
    assert code == 0, err
    (trial,) = read_recording(out).trials
    stamps = bag.joint_state_times()
    # Time is header.stamp (not the log time, 0.3 ms later), from the first message.
    ns = np.array([round(t * 1e9) for t in stamps])
    assert np.array_equal(trial.time, (ns - ns[0]) * 1e-9)
    assert np.array_equal(trial["position"], bag.knee_position(stamps))
    # /motor/current (1 kHz, log time) interpolated onto the 500 Hz stamps: linear
    # interpolation of a 1.5 Hz sine at 1 ms errs by at most h^2/8 w^2 A = 1e-5 N m.
    expected = 0.0906 * bag.motor_current(stamps)
    assert np.max(np.abs(trial["torque"] - expected)) < 1.1e-5
    assert trial.metadata["time"] == "header.stamp of /joint_states"
    assert trial.metadata["topics"]["/joint_states"] == "sensor_msgs/msg/JointState"
    assert "torque" in trial.metadata["resampled"]
    # The jittered 500 Hz clock and the interpolation are both said.
    assert "the clock jitters" in err and "interpolated linearly" in err
    assert "1000 samples" in stdout


def test_index_and_effort_are_the_same_entries(bag_file, tmp_path, capsys):
    out = tmp_path / "knee.mcap"
    command = _import(bag_file, out, "position=/joint_states.position[1]",
                      "torque=/joint_states.effort[knee]")  # fmt: skip
    assert _run(command, capsys)[0] == 0
    (trial,) = read_recording(out).trials
    stamps = bag.joint_state_times()
    assert np.array_equal(trial["position"], bag.knee_position(stamps))
    assert np.array_equal(trial["torque"], bag.knee_effort(stamps))
    assert "resampled" not in trial.metadata  # one topic: nothing interpolated


def test_inspect_lists_topics_types_rates_and_joint_names(bag_file, capsys):
    code, out, err = _run(f"inspect {bag_file}", capsys)
    assert code == 0, err
    assert "/joint_states: sensor_msgs/msg/JointState, 1000 messages" in out
    assert "joints: hip, knee, ankle" in out and "position[]" in out
    assert "/motor/current: std_msgs/msg/Float64, 2001 messages, 1000 Hz, time from log time" in out
    code, out, _ = _run(f"inspect {bag_file} --json", capsys)
    topics = {t["topic"]: t for t in json.loads(out)}
    assert topics["/joint_states"]["joints"] == ["hip", "knee", "ankle"]
    assert topics["/joint_states"]["rate"] == pytest.approx(500, rel=0.01)
    assert topics["/motor/current"]["fields"] == ["data"]


@pytest.mark.parametrize(
    "channel, fragments",
    [
        ("position=/joint_state.position[knee]", ["no topic '/joint_state'", "/joint_states (sensor_msgs/msg/JointState)"]),
        ("position=/joint_states.position[elbow]", ["no joint 'elbow'", "names: hip, knee, ankle"]),
        ("position=/joint_states.position[5]", ["has 3 entries", "[5] is out of range"]),
        ("position=/joint_states.positon[knee]", ["no field 'positon'", "fields: header, name, position"]),
        ("position=/joint_states.position", ["is an array of 3, not a number", "add [KEY]"]),
    ],
)  # fmt: skip
def test_bad_bag_channels_exit_2_with_one_line(bag_file, tmp_path, capsys, channel, fragments):
    out = tmp_path / "x.mcap"
    code, _, err = _run(_import(bag_file, out, channel), capsys)
    assert code == 2 and err.count("\n") == 1 and str(bag_file) in err, err
    for fragment in fragments:
        assert fragment in err, err
    assert not out.exists()


def test_a_bag_without_stamps_exits_2_and_the_log_time_can_be_asked_for(tmp_path, capsys):
    unstamped = bag.write_bag(tmp_path / "nostamp.mcap", stamps=False)
    out = tmp_path / "x.mcap"
    code, _, err = _run(_import(unstamped, out, "position=/joint_states.position[knee]"), capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "header.stamp is 0 in all 1000 messages" in err and "/joint_states.log_time" in err
    command = _import(
        unstamped, out, "time=/joint_states.log_time", "position=/joint_states.position[knee]"
    )
    assert _run(command, capsys)[0] == 0
    (trial,) = read_recording(out).trials
    assert trial.metadata["time"] == "log_time of /joint_states"


def test_a_diffsim_recording_is_not_imported_as_a_bag(tmp_path, capsys):
    recording = "recordings/free_swing.mcap"
    code, _, err = _run(_import(recording, tmp_path / "x.mcap", "position=/a.b"), capsys)
    assert code == 2 and "without ROS 2 (ros2msg) schemas" in err
