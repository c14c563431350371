"""Write a small ROS 2 bag (MCAP, CDR messages) with mcap-ros2-support's writer, for tests
and README: `python tests/make_ros2_bag.py OUT.mcap`.

Topics:
- /joint_states (sensor_msgs/msg/JointState, header.stamp set): joints hip, knee, ankle at
  500 Hz for 2 s on a clock with 1.2 % jitter; knee position 0.3 sin(2 pi 1.5 t) rad, knee
  effort 2 cos(2 pi 1.5 t) N m; the stamps start at 1.7e9 s (a UNIX time).
- /motor/current (std_msgs/msg/Float64, no header: log time): 1 kHz, 10 sin(2 pi 1.5 t) A.
- /diagnostics_text (std_msgs/msg/String): one message, to be ignored.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer

JOINT_STATE = """\
std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
FLOAT64 = "float64 data\n"
STRING = "string data\n"
START_NS = 1_700_000_000 * 10**9
JOINTS = ("hip", "knee", "ankle")
RATE, DURATION, JITTER, FREQUENCY = 500.0, 2.0, 0.012, 1.5


def joint_state_times(seed: int = 0) -> np.ndarray:
    """Stamps [s from the first]: a 500 Hz grid, each tick early or late by 1.2 % rms."""
    n = int(RATE * DURATION)
    rng = np.random.default_rng(seed)
    jitter = JITTER / RATE * rng.standard_normal(n)
    jitter[0] = 0.0
    return np.arange(n) / RATE + jitter


def knee_position(t):
    return 0.3 * np.sin(2 * np.pi * FREQUENCY * t)


def knee_effort(t):
    return 2.0 * np.cos(2 * np.pi * FREQUENCY * t)


def motor_current(t):
    return 10.0 * np.sin(2 * np.pi * FREQUENCY * t)


def write_bag(path, *, stamps: bool = True, seed: int = 0) -> Path:
    """The bag at `path`; `stamps=False` leaves every header.stamp at 0 (never set)."""
    path = Path(path)
    with open(path, "wb") as f, Writer(f) as writer:
        joint_state = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
        number = writer.register_msgdef("std_msgs/msg/Float64", FLOAT64)
        text = writer.register_msgdef("std_msgs/msg/String", STRING)
        for t in joint_state_times(seed):
            ns = START_NS + round(t * 1e9)
            # Log time 0.3 ms after the stamp: the recorder's, not the sensor's, clock.
            message = {
                "header": {
                    "stamp": {"sec": ns // 10**9 if stamps else 0,
                              "nanosec": ns % 10**9 if stamps else 0},
                    "frame_id": "",
                },
                "name": list(JOINTS),
                "position": [0.1, float(knee_position(t)), -0.2],
                "velocity": [0.0, 0.0, 0.0],
                "effort": [0.0, float(knee_effort(t)), 0.0],
            }  # fmt: skip
            writer.write_message("/joint_states", joint_state, message, log_time=ns + 300_000)
        for k in range(int(1000 * DURATION) + 1):
            t = k / 1000
            ns = START_NS + round(t * 1e9)
            writer.write_message(
                "/motor/current", number, {"data": float(motor_current(t))}, log_time=ns
            )
        writer.write_message("/diagnostics_text", text, {"data": "ok"}, log_time=START_NS)
    return path


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python tests/make_ros2_bag.py OUT.mcap")
    print(f"wrote {write_bag(sys.argv[1])}")
