"""`simulate_walking`: a synthetic walking trial of the knee-ankle leg -> `diffsim.Recording`."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import numpy as np

from ._leg_gains import adaptation, walking_gains
from ._leg_joints import LegJoints, elery_joints
from ._mjx_model import CONVERGED_ITERATIONS, leg_mjx_model
from ._model import ANKLE, HIP, KNEE, PELVIS_X, PELVIS_Z
from ._reference_gait import ReferenceGait
from ._simulate_leg import simulate_leg
from ._walking_controller import WalkingGains
from ._walking_loss import walking_controller
from ._walking_trial import walking_trial


def simulate_walking(
    speed: float = 1.1,
    strides: int = 10,
    *,
    joints: LegJoints | None = None,
    gains: WalkingGains | None = None,
    subject: str = "able-bodied",
    sample_period: float = 1e-3,
    reference: ReferenceGait | None = None,
    name: str = "walking",
):
    """A synthetic walking trial of the knee-ankle leg -> `diffsim.Recording`.

    Args:
        speed: walking speed [m/s], 0.9 to 1.6 (Table V).
        strides: about this many strides (nominal stride time `stride_period`).
        joints: knee and ankle joint models (default `elery_joints()`); give known friction
            and damping here to make identification data.
        gains: controller gains (default `walking_gains(speed, subject)`: Table IV + Table V,
            adapted to this leg above 1.3 m/s).
        sample_period: controller tick = MuJoCo step [s].
        reference: the reference stride (default the shipped one).

    Channels (SI): knee/ankle/hip .position [rad], pelvis_x/pelvis_z .position (the
    trolley's slides, MuJoCo qpos: forward and height less the leg length) [m] (with them
    the recording holds the whole MuJoCo state, for inverse dynamics), knee/ankle .velocity
    [rad/s],
    knee/ankle .torque (actuator, after saturation) [N m], grf (vertical) [N], phase (the
    hip's gait phase in [0, 1)) [1], controller.phase (controller state index into
    `STATES`) [1]. Raises `InputError` for a speed outside Table V and `SimulationError` if
    the simulation diverges.
    """
    from .._errors import InputError, SimulationError
    from .._recording import Channel, Recording, Trial
    from .._units import role_unit
    from ._reference_gait import ATTRIBUTION, load_reference_gait
    from ._walking_controller import STATES

    if strides <= 0:
        raise InputError(f"strides must be positive, got {strides}")
    reference = load_reference_gait() if reference is None else reference
    joints = elery_joints() if joints is None else joints
    # What the default departs from Table IV/V by, for the recording's readers.
    changes = adaptation(speed, subject) if gains is None else None
    gains = walking_gains(speed, subject) if gains is None else gains
    trial = walking_trial(reference, speed=speed, strides=strides, sample_period=sample_period)
    # Forward only, so the contact is solved to convergence (see `leg_mjx_model`).
    model = leg_mjx_model(sample_period, iterations=CONVERGED_ITERATIONS)
    controller = walking_controller(gains, reference)
    out = jax.jit(functools.partial(simulate_leg, model=model))(joints, controller, trial)
    out = jax.tree.map(np.asarray, out)
    bad = ~np.all(np.isfinite(out.qpos), axis=-1)
    if bad.any():
        k = int(np.argmax(bad))
        raise SimulationError(f"walking simulation diverged at t = {k * sample_period:.3f} s")
    signals = {
        "knee.position": out.qpos[:, KNEE],
        "ankle.position": out.qpos[:, ANKLE],
        "hip.position": out.qpos[:, HIP],
        "pelvis_x.position": out.qpos[:, PELVIS_X],
        "pelvis_z.position": out.qpos[:, PELVIS_Z],
        "knee.velocity": out.qvel[:, KNEE],
        "ankle.velocity": out.qvel[:, ANKLE],
        "knee.torque": out.torque[:, 0],
        "ankle.torque": out.torque[:, 1],
        "grf": out.grf,
        "phase": np.mod(out.phase, 1.0),
        "controller.phase": out.state.astype(float),
    }
    channels = {
        k: Channel(v, role_unit(k, "prismatic" if k.startswith("pelvis") else "rotary"))
        for k, v in signals.items()
    }
    metadata = {
        "speed": speed,
        "subject": subject,
        "controller": {
            "kind": "walking_fsm",
            "states": list(STATES),
            **_plain(gains),
            # Table IV/V changes in the default gains (None: gains given by the caller).
            "adaptation": changes,
        },
        "joints": {"knee": _plain(joints.knee), "ankle": _plain(joints.ankle)},
        "reference": ATTRIBUTION,
        "timestep": sample_period,
    }
    time = np.arange(trial.length) * sample_period
    return Recording((Trial(name, "walking", "rotary", time, channels, metadata),))


def _plain(module) -> dict:
    """A module's array leaves as JSON-able floats / lists (nested modules flattened)."""
    import dataclasses

    values = {}
    for field in dataclasses.fields(module):
        value = getattr(module, field.name)
        if isinstance(value, eqx.Module):
            values.update(_plain(value))
        elif isinstance(value, str | int | tuple) and not hasattr(value, "shape"):
            values[field.name] = list(value) if isinstance(value, tuple) else value
        else:
            array = np.asarray(value, dtype=float)
            # JSON has no infinity: an inactive limit is written as null.
            values[field.name] = np.where(np.isfinite(array), array, np.nan).tolist()
            values[field.name] = _nan_to_none(values[field.name])
    return values


def _nan_to_none(value):
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return None if value != value else value
