"""Recordings from a model: synthetic trials with the sensor model, and replays of logs.

`synthetic_recording` turns generated excitation (`diffsim._trials`) into the recording a
bench would have logged; `replay_recording` re-simulates each trial of a recording from its
recorded inputs, reference and controller. Both return `Recording`s, the CLI writes them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import jax
import numpy as np

from . import _trials
from ._errors import InputError, SimulationError
from ._recording import Channel, Recording, Trial
from ._simulate import Trajectory, TrialInputs, simulate
from ._units import role_unit
from .controllers import AbstractController, Playback
from .documents.model import Model, controller_spec, joint_parameters

TRIAL_KINDS = ("chirp", "free_swing", "step", "sine")

# One compiled simulate for every trial of a recording (same shapes compile once).
_simulate = jax.jit(simulate, static_argnames="substeps")


def generate_inputs(kind: str, *, closed_loop: bool, **options) -> TrialInputs:
    """Excitation for a synthetic trial; `options` are the generator's keyword arguments."""
    options = {k: v for k, v in options.items() if v is not None}
    if kind == "chirp":
        return (_trials.position_chirp if closed_loop else _trials.torque_chirp)(**options)
    if kind == "free_swing":
        options.pop("amplitude", None)
        return _trials.free_swing(**options)
    if kind in ("step", "sine"):
        return getattr(_trials, kind)(closed_loop=closed_loop, **options)
    raise InputError(f"unknown trial kind {kind!r}; choose from {TRIAL_KINDS + ('walking',)}")


def check_finite(trajectory: Trajectory, joint, *, where: str) -> None:
    """Raise `SimulationError` naming the time and the parameters if the run diverged."""
    finite = np.isfinite(np.asarray(trajectory.position)) & np.isfinite(
        np.asarray(trajectory.velocity)
    )
    if not finite.all():
        k = int(np.argmin(finite))
        params = ", ".join(f"{n}={v:g}" for n, v in joint_parameters(joint).items())
        raise SimulationError(
            f"{where}: simulation diverged at t = {float(trajectory.time[k]):.6g} s "
            f"(sample {k}) with {params}; try more substeps",
            parameter="substeps",
        )


def _trial_from(
    name: str,
    kind: str,
    model: Model,
    inputs: TrialInputs,
    trajectory: Trajectory,
    controller: AbstractController,
    metadata: Mapping[str, Any],
) -> Trial:
    joint = model.joint.kind
    channels = {"position": Channel(trajectory.measured_position, role_unit("position", joint))}
    closed_loop = not isinstance(controller, Playback)
    channels["torque"] = Channel(trajectory.command, role_unit("torque", joint))
    if closed_loop:
        channels["reference"] = Channel(inputs.reference, role_unit("reference", joint))
    if np.any(np.asarray(inputs.external) != 0):
        channels["external"] = Channel(inputs.external, role_unit("external", joint))
    meta = dict(metadata)
    # Say whether gravity acted: `identify` takes a chirp or a step to be horizontal unless
    # its metadata says otherwise, and a model with a gravity term simulates every trial with it.
    meta.setdefault("gravity", bool("gravity" in model.joint.terms and model.joint.gravity != 0))
    if closed_loop:
        meta["controller"] = controller_spec(controller)
    return Trial(name, kind, joint, np.asarray(trajectory.time), channels, meta)


def synthetic_recording(
    model: Model,
    kinds: Sequence[str],
    *,
    seed: int = 0,
    substeps: int = 10,
    options: Mapping[str, Any] | None = None,
) -> Recording:
    """One synthetic trial per entry of `kinds`, measured through the model's sensor.

    Args:
        model: parameters, and the controller (closed loop) if the model file has one.
        kinds: "chirp", "free_swing", "step", "sine".
        seed: for the sensor noise (each trial gets its own stream).
        substeps: plant substeps per controller tick.
        options: generator options (duration, rate, amplitude, f0, f1, ...).
    """
    options = dict(options or {})
    if model.sample_rate is not None and options.get("rate") is None:
        options["rate"] = model.sample_rate
    keys = jax.random.split(jax.random.key(seed), len(kinds))
    trials = []
    for i, kind in enumerate(kinds):
        controller = model.controller
        if kind == "free_swing" or controller is None:
            controller = Playback()
        inputs = generate_inputs(kind, closed_loop=not isinstance(controller, Playback), **options)
        trajectory = _simulate(
            model.joint, controller, inputs, substeps=substeps, sensor=model.sensor, key=keys[i]
        )
        name = kind if kinds.count(kind) == 1 else f"{kind}_{i}"
        check_finite(trajectory, model.joint, where=name)
        meta = {
            "source": "diffsim simulate",
            "seed": seed,
            "substeps": substeps,
            "sample_rate": 1.0 / inputs.sample_period,
            "truth": dict(model.document.get("parameters", {})),
            "friction": model.joint.friction,
        }
        trials.append(_trial_from(name, kind, model, inputs, trajectory, controller, meta))
    return Recording(tuple(trials), {"source": "diffsim simulate"})


def replay_trial(
    joint, controller: AbstractController, inputs: TrialInputs, *, substeps: int = 10
) -> Trajectory:
    """One simulation over a whole trial from its inputs and initial state (`inputs`), under
    `controller`, no sensor noise: what `replay_recording` runs for each trial, and what
    `identify` runs from each trial's fitted initial state to judge the model (a free run)."""
    return _simulate(joint, controller, inputs, substeps=substeps)


def replay_recording(model: Model, recording: Recording, *, substeps: int = 10) -> Recording:
    """Re-simulate every trial from its recorded inputs and controller (the recording's own,
    else the model's, else open-loop playback); no sensor noise.

    Each replayed trial's metadata holds `relative_error` ||q_sim - q_m|| / ||q_m||.
    """
    trials = []
    for trial in recording.trials:
        if "position" not in trial.channels:
            raise InputError(f"trial {trial.name!r} has no position channel to replay")
        inputs = _trials.inputs_from_trial(trial)
        controller = _trials.controller_from_trial(trial)
        if isinstance(controller, Playback) and model.controller is not None:
            controller = model.controller
        trajectory = replay_trial(model.joint, controller, inputs, substeps=substeps)
        check_finite(trajectory, model.joint, where=trial.name)
        measured = np.asarray(trial["position"])
        error = float(
            np.linalg.norm(np.asarray(trajectory.position) - measured) / np.linalg.norm(measured)
        )
        meta = dict(trial.metadata, source="diffsim simulate --replay", relative_error=error)
        out = _trial_from(trial.name, trial.kind, model, inputs, trajectory, controller, meta)
        trials.append(Trial(out.name, out.kind, out.joint, trial.time, out.channels, out.metadata))
    return Recording(tuple(trials), {"source": "diffsim simulate --replay"})
