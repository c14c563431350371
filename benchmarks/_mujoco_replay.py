"""Step an exported MJCF with MuJoCo itself (`mujoco.mj_step`), as a bench would drive it.

Shared by `benchmarks/export_mujoco.py` (the RESULTS.md figures) and `tests/test_export_mujoco.py`.
No diffsim code runs here: the loop, the zero-order hold and the EMPS cascade controller are
written out again in numpy so that MuJoCo is checked against the recording, not against diffsim.

Each controller tick: read the position (the tick's sample), set ctrl, hold it for `substeps`
MuJoCo steps (the exported timestep is the tick / substeps).
"""

from __future__ import annotations

import mujoco
import numpy as np


def load(xml: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(xml)
    return model, mujoco.MjData(model)


def _start(model, data, initial_position, initial_velocity):
    mujoco.mj_resetData(model, data)
    data.qpos[0] = initial_position
    data.qvel[0] = initial_velocity
    mujoco.mj_forward(model, data)


def open_loop(
    xml: str,
    torque: np.ndarray,
    *,
    initial_position: float,
    initial_velocity: float,
    substeps: int = 10,
) -> np.ndarray:
    """Position at each tick under a recorded joint-side torque [N m or N], ctrl = torque / gear."""
    model, data = load(xml)
    gear = model.actuator_gear[0, 0]
    _start(model, data, initial_position, initial_velocity)
    position = np.empty(len(torque))
    for k, u in enumerate(torque):
        position[k] = data.qpos[0]
        data.ctrl[0] = u / gear
        for _ in range(substeps):
            mujoco.mj_step(model, data)
    return position


def cascade(
    xml: str,
    reference: np.ndarray,
    *,
    kp: float,
    kv: float,
    drive_gain: float,
    saturation: float,
    sample_period: float,
    initial_position: float,
    initial_velocity: float,
    substeps: int = 10,
) -> tuple[np.ndarray, np.ndarray]:
    """The EMPS loop (Janot et al. 2019, eq. 6) closed around MuJoCo: position and force.

    nu = kp kv (q_r - q) - kv dq, dq = (q_f(k) - q_f(k-1)) / T, q_f(k) = (q(k) + q(k-1)) / 2,
    F = g_tau sat(nu); the filter starts at rest at the first sample.
    """
    model, data = load(xml)
    gear = model.actuator_gear[0, 0]
    _start(model, data, initial_position, initial_velocity)
    position, force = np.empty(len(reference)), np.empty(len(reference))
    previous = filtered_previous = initial_position
    for k, q_r in enumerate(reference):
        q = data.qpos[0]
        filtered = 0.5 * (q + previous)
        velocity = (filtered - filtered_previous) / sample_period
        previous, filtered_previous = q, filtered
        voltage = np.clip(kp * kv * (q_r - q) - kv * velocity, -saturation, saturation)
        position[k], force[k] = q, drive_gain * voltage
        data.ctrl[0] = force[k] / gear
        for _ in range(substeps):
            mujoco.mj_step(model, data)
    return position, force


def rmse(position: np.ndarray, measured: np.ndarray) -> float:
    return float(np.sqrt(np.mean((position - measured) ** 2)))
