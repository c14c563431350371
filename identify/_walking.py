"""Walking recordings for identification: one leg joint's equation of motion, isolated.

A walk through the MJX leg (`diffsim simulate --trial walking`) cannot be fitted as a whole
by output error: heel and toe contact chatter makes the cost rough, and reverse mode gives
only local gradients. But the knee (or the ankle) obeys one scalar equation, and the rest
of the leg enters it only through the recorded kinematics. With the whole MuJoCo state in
the recording (pelvis_x, pelvis_z, hip, knee, ankle positions), the rigid leg's inverse
dynamics (MuJoCo `mj_inverse`, constraints off, the joint's own armature and damping 0)
gives tau_rigid(q, dq, ddq), the generalised force the links need at that joint. In swing
(no ground contact, the joint off its limits) the joint's actuator and friction supply all
of it:

    tau_cmd + tau_friction - J_reflected ddq - b dq = tau_rigid.

Adding J_link ddq (J_link: the links' inertia about the joint, constant, at the other joint
at 0) to both sides makes it a one-joint problem with a fixed inertia J_link + J_reflected:

    (J_link + J_reflected) ddq + b dq + F(dq) = tau_cmd + J_link ddq - tau_rigid =: tau_eff,

an open-loop, gravity-free trial (gravity, the thigh's and pelvis's motion and the other
joint's coupling are all in tau_eff) that the ordinary identify machinery fits, jointly with
free swings and chirps of the same joint. Velocities and accelerations come from the
positions by the differences MuJoCo's semi-implicit Euler step makes exact:
dq_k = (q_k - q_{k-1}) / h, ddq_k = (q_{k+1} - 2 q_k + q_{k-1}) / h^2. (That step takes the
joint damping implicitly, b dq_{k+1}: to the one-joint model an extra inertia h b, 0.16 %
for b = 0.8 N m s/rad at 1 kHz, which the fit absorbs.)

Only the swings are used (each a separate trial, `SWING_MARGIN` inside the contact-free
stretch): in stance the contact forces, which this recording does not hold in full, act
on the joint too.
"""

from __future__ import annotations

import mujoco
import numpy as np

from diffsim import InputError, Trial
from diffsim._recording import Channel

JOINTS = ("knee", "ankle")
STATE = ("pelvis_x", "pelvis_z", "hip", "knee", "ankle")  # MuJoCo qpos order of the leg
SWING_MARGIN = 0.02  # s kept clear of the last and the next ground contact
LIMIT_MARGIN = 0.02  # rad kept clear of the joint's range ends
MIN_SWING = 0.1  # s: shorter contact-free stretches are left out
CONTACT_FORCE = 1e-6  # N: above this vertical ground force the foot touches


def is_walking(trial: Trial) -> bool:
    return trial.kind == "walking" and "knee.position" in trial.channels


def link_inertia(joint: str) -> float:
    """The leg's links' inertia about `joint` with the other leg joint at 0 [kg m^2] (the
    shank and foot about the knee, the foot about the ankle): the mass-matrix diagonal."""
    model, data = _model(1e-3)
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    index = STATE.index(joint)
    return float(full[index, index])


def _model(timestep: float):
    from diffsim.leg import leg_model

    model = leg_model(timestep=timestep)
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return model, mujoco.MjData(model)


def _state(trial: Trial, where: str) -> np.ndarray:
    missing = [f"{n}.position" for n in STATE if f"{n}.position" not in trial.channels]
    if missing:
        raise InputError(
            f"{where}: a walking trial needs the leg's whole state for inverse dynamics; "
            f"missing channel {missing[0]!r} (have: {', '.join(trial.channels)})"
        )
    q = np.stack([np.asarray(trial[f"{n}.position"], dtype=float) for n in STATE], axis=-1)
    bad = np.argwhere(~np.isfinite(q))
    if len(bad):
        k, j = bad[0]
        raise InputError(f"{where}, channel '{STATE[j]}.position', sample {k}: not finite")
    return q


def rigid_torque(q: np.ndarray, timestep: float, joint: str) -> tuple[np.ndarray, np.ndarray]:
    """(tau_rigid at `joint` [N m], its acceleration [rad/s^2]) at samples 1 .. n-2 of the
    leg state q [n, 5], from its Euler differences."""
    v = np.diff(q, axis=0) / timestep  # v[k - 1] = dq_k
    a = np.diff(v, axis=0) / timestep  # a[k - 1] = ddq_k
    model, data = _model(timestep)
    index = STATE.index(joint)
    out = np.empty(len(a))
    for k in range(len(a)):
        data.qpos[:], data.qvel[:], data.qacc[:] = q[k + 1], v[k], a[k]
        mujoco.mj_inverse(model, data)
        out[k] = data.qfrc_inverse[index]
    return out, a[:, index]


def swings(grf: np.ndarray, position: np.ndarray, sample_period: float, joint: str):
    """(first, last) sample ranges, end exclusive, of the contact-free stretches with the
    joint off its range ends, trimmed by `SWING_MARGIN`."""
    from diffsim.leg._model import ANKLE_RANGE, KNEE_RANGE

    low, high = KNEE_RANGE if joint == "knee" else ANKLE_RANGE
    free = (grf <= CONTACT_FORCE) & (position > low + LIMIT_MARGIN)
    free &= position < high - LIMIT_MARGIN
    edges = np.diff(np.concatenate([[0], free.astype(int), [0]]))
    margin = int(round(SWING_MARGIN / sample_period))
    ranges = []
    for first, last in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        first, last = first + margin, last - margin
        if (last - first) * sample_period >= MIN_SWING:
            ranges.append((int(first), int(last)))
    return ranges


def joint_trials(trial: Trial, joint: str = "knee", *, source: str = "") -> list[Trial]:
    """A walking trial -> one open-loop, gravity-free trial of `joint` per swing (see the
    module docstring); other trials are returned unchanged."""
    if not is_walking(trial):
        return [trial]
    where = f"{source}: trial {trial.name!r}" if source else f"trial {trial.name!r}"
    if joint not in JOINTS:
        raise InputError(f"joint {joint!r} is not one of {JOINTS}", parameter="joint")
    for name in (f"{joint}.torque", "grf"):
        if name not in trial.channels:
            raise InputError(f"{where}: walking trial has no {name!r} channel")
    h = trial.sample_period
    q = _state(trial, where)
    tau_rigid, accel = rigid_torque(q, h, joint)
    command = np.asarray(trial[f"{joint}.torque"], dtype=float)
    effective = command[1:-1] + link_inertia(joint) * accel - tau_rigid
    position = q[1:-1, STATE.index(joint)]
    grf = np.asarray(trial["grf"], dtype=float)[1:-1]
    time = np.asarray(trial.time)[1:-1]
    out = []
    for i, (first, last) in enumerate(swings(grf, position, h, joint)):
        channels = {
            "position": Channel(position[first:last], "rad"),
            "torque": Channel(effective[first:last], "N m"),
        }
        metadata = {"gravity": False, "source_trial": trial.name, "leg_joint": joint}
        name = f"{trial.name}.{joint}.swing{i}"
        out.append(Trial(name, "walking", "rotary", time[first:last], channels, metadata))
    if not out:
        raise InputError(f"{where}: no swing of at least {MIN_SWING} s without ground contact")
    return out


def expand(trials, joint: str = "knee", *, source: str = "") -> list[Trial]:
    """Every walking trial replaced by its `joint_trials`; the others kept."""
    return [t for trial in trials for t in joint_trials(trial, joint, source=source)]
