"""Trial generators (synthetic excitation) and the bridge from a recorded `Trial`.

Generators return `TrialInputs` at the controller rate, in SI units:

- `torque_chirp`: open-loop torque sweep (the Elery Appendix A / Caputo bandwidth test);
- `position_chirp`: a reference sweep for a closed loop;
- `free_swing`: released from an angle with no input;
- `step`, `sine`: torque (open loop) or reference (closed loop) steps and sines.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from ._recording import Trial
from ._simulate import TrialInputs, trial_inputs
from .controllers import AbstractController, Playback
from .documents.model import controller_from_spec


def _time(duration: float, rate: float) -> np.ndarray:
    return np.arange(int(round(duration * rate))) / rate


def chirp_signal(time, f0: float, f1: float, duration: float) -> np.ndarray:
    """sin of a phase whose frequency sweeps linearly from f0 to f1 [Hz] over `duration`."""
    phase = 2 * math.pi * (f0 * time + 0.5 * (f1 - f0) / duration * time**2)
    return np.sin(phase)


def torque_chirp(
    *, duration=20.0, rate=1000.0, f0=0.1, f1=20.0, amplitude=1.0, bias=0.0, **initial
) -> TrialInputs:
    """Open-loop torque chirp amplitude [N m] about `bias` from f0 to f1 [Hz]."""
    t = _time(duration, rate)
    return trial_inputs(
        1 / rate, torque=bias + amplitude * chirp_signal(t, f0, f1, duration), **initial
    )


def position_chirp(*, duration=20.0, rate=1000.0, f0=0.1, f1=10.0, amplitude=0.2, **initial):
    """Reference chirp of `amplitude` [rad] for a closed loop."""
    t = _time(duration, rate)
    return trial_inputs(
        1 / rate, reference=amplitude * chirp_signal(t, f0, f1, duration), **initial
    )


def free_swing(*, duration=6.0, rate=1000.0, initial_position=1.0, initial_velocity=0.0):
    """No input: the joint released from `initial_position` [rad] swings under gravity."""
    n = int(round(duration * rate))
    return trial_inputs(
        1 / rate, length=n, initial_position=initial_position, initial_velocity=initial_velocity
    )


def step(*, duration=2.0, rate=1000.0, amplitude=1.0, at=0.1, closed_loop=False, **initial):
    """A step of `amplitude` at time `at` [s]: torque [N m], or reference [rad] if closed loop."""
    t = _time(duration, rate)
    signal = np.where(t >= at, amplitude, 0.0)
    key = "reference" if closed_loop else "torque"
    return trial_inputs(1 / rate, **{key: signal}, **initial)


def sine(*, duration=5.0, rate=1000.0, frequency=1.0, amplitude=1.0, closed_loop=False, **initial):
    """A sine of `frequency` [Hz]: torque [N m], or reference [rad] if closed loop."""
    t = _time(duration, rate)
    signal = amplitude * np.sin(2 * math.pi * frequency * t)
    key = "reference" if closed_loop else "torque"
    return trial_inputs(1 / rate, **{key: signal}, **initial)


def inputs_from_trial(trial: Trial, *, joint_name: str | None = None) -> TrialInputs:
    """The recorded inputs of a trial (reference, applied torque, external torque) and its
    initial state (measured position; velocity from the first two samples).

    For a joint of a multi-joint trial (walking), `joint_name` selects "knee.position" etc.
    """
    prefix = f"{joint_name}." if joint_name else ""

    def channel(role):
        name = prefix + role
        return jnp.asarray(trial[name]) if name in trial.channels else None

    position = np.asarray(trial[prefix + "position"])
    period = trial.sample_period
    velocity0 = (position[1] - position[0]) / period if len(position) > 1 else 0.0
    if prefix + "velocity" in trial.channels:
        velocity0 = float(trial[prefix + "velocity"][0])
    return trial_inputs(
        period,
        reference=channel("reference"),
        torque=channel("torque"),
        external=channel("external"),
        initial_position=float(position[0]),
        initial_velocity=float(velocity0),
        length=len(position),
    )


def controller_from_trial(trial: Trial) -> AbstractController:
    """The controller the log says produced a trial; open-loop playback if it says none."""
    spec = trial.metadata.get("controller")
    return controller_from_spec(spec) if spec else Playback()
