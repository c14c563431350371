"""What a fit reads from a recorded `Trial`: the measured position, the input, the controller.

A trial is open loop (its `torque` channel drives the joint through `Playback`), closed loop
(its metadata names a controller, which is simulated from the `reference` channel), or
unforced (a free swing). A recorded `external` torque (a load, an interaction force) acts
beside either. Whether gravity acts follows the kind: free swings and walking have it;
chirps, steps and sines are taken to be horizontal; `"gravity": true/false` in the trial
metadata (`diffsim import --gravity`) overrides that.

A trial whose clock jitters (`diffsim.importers.clock`) is resampled onto an even grid of its
mean spacing (position and reference by cubic spline, torques linearly), and says so in its
`notes`; one with gaps is refused.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import scipy.interpolate
import scipy.signal

from diffsim import InputError, Trial
from diffsim.importers.clock import clock

_GRAVITY_KINDS = ("free_swing", "walking")
_USED = ("position", "torque", "reference", "external")
# Recorded but not fitted: measured velocity and torque check a fit (report), not drive it.
_NOT_FITTED = ("velocity", "torque_measured", "current", "voltage", "phase")


@dataclasses.dataclass(frozen=True, eq=False)
class TrialData:
    """One trial, SI units, as numpy arrays of shape [time].

    Attributes:
        name: the trial name.
        kind: the trial kind.
        joint: "rotary" or "prismatic".
        sample_period: controller tick [s].
        position: measured position [rad or m].
        torque: applied or commanded torque [N m or N]; None if the trial has none.
        reference: reference position [rad or m]; None if none.
        controller: the controller spec from the metadata; None for open loop.
        gravity: whether gravity acts on the joint in this trial.
        external: external torque on the joint [N m or N]; None if none recorded.
        start: seconds cut from the recorded start (a window or a detected release).
        notes: what was done to the recorded trial, or doubts about it, for the user.
    """

    name: str
    kind: str
    joint: str
    sample_period: float
    position: np.ndarray
    torque: np.ndarray | None = None
    reference: np.ndarray | None = None
    controller: Mapping[str, Any] | None = None
    gravity: bool = False
    external: np.ndarray | None = None
    start: float = 0.0
    notes: tuple[str, ...] = ()

    @property
    def closed_loop(self) -> bool:
        return self.controller is not None and self.controller.get("type") != "playback"

    @property
    def forced(self) -> bool:
        """Whether a known torque drives the joint (so the torque scale, the inertia, is
        known): the actuator's or an external one."""
        return self.torque is not None or self.external is not None

    def __len__(self) -> int:
        return len(self.position)


# The largest |value| of a position [rad, m] or torque [N m, N] taken as meant.
MAX_MAGNITUDE = 1e6


def trial_data(trial: Trial, *, source: str = "") -> TrialData:
    """Check a recorded trial and take what a fit needs; `InputError` naming what is wrong."""
    where = f"{source}: trial {trial.name!r}" if source else f"trial {trial.name!r}"
    if "position" not in trial.channels:
        raise InputError(f"{where} has no 'position' channel (channels: {list(trial.channels)})")
    if trial.time.size < 50:
        raise InputError(f"{where} has only {trial.time.size} samples; a fit needs at least 50")
    channels = {}
    for role in _USED:
        if role in trial.channels:
            values = np.asarray(trial[role], dtype=np.float64)
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                raise InputError(f"{where}, channel {role!r}, sample {bad[0]}: not finite")
            big = np.flatnonzero(np.abs(values) > MAX_MAGNITUDE)
            if big.size:  # squared in the residuals, 1e300 overflows to inf, then NaN
                raise InputError(
                    f"{where}, channel {role!r}, sample {big[0]}: {values[big[0]]:g} is beyond "
                    f"+-{MAX_MAGNITUDE:g} SI units (a scale or unit error?)"
                )
            channels[role] = values
    period, channels, notes = _on_grid(trial, channels, where)
    if np.ptp(channels["position"]) == 0:
        raise InputError(
            f"{where}, channel 'position': constant ({channels['position'][0]:g}) over the whole "
            "trial: no motion to identify from"
        )
    controller = trial.metadata.get("controller")
    if controller is not None and controller.get("type") not in (None, "playback"):
        if "reference" not in channels:
            raise InputError(
                f"{where}: closed loop ({controller.get('type')}) but no 'reference' channel"
            )
    notes += _unused(trial, channels, controller, where)
    gravity = bool(trial.metadata.get("gravity", trial.kind in _GRAVITY_KINDS))
    if trial.joint != "rotary":
        gravity = False
    return TrialData(
        name=trial.name,
        kind=trial.kind,
        joint=trial.joint,
        sample_period=period,
        position=channels["position"],
        torque=channels.get("torque"),
        reference=channels.get("reference"),
        controller=dict(controller) if controller else None,
        gravity=gravity,
        external=channels.get("external"),
        notes=tuple(notes),
    )


def _on_grid(trial: Trial, channels: dict, where: str) -> tuple[float, dict, list[str]]:
    """(sample period [s], channels on an even grid, notes): as recorded when the clock is a
    grid; resampled onto the grid of the mean spacing when it jitters; `InputError` on gaps."""
    c = clock(trial.time)
    if c.gaps.size:
        k = int(c.gaps[0])
        step = float(trial.time[k + 1] - trial.time[k])
        raise InputError(
            f"{where}: uneven sampling at sample {k + 1} (step {step:g} s, median {c.period:g} s): "
            f"a gap ({c.gaps.size} in all); fit the parts on either side as separate trials"
        )
    if not c.jittered:
        return trial.sample_period, channels, []
    n = trial.time.size
    grid = trial.time[0] + (trial.time[-1] - trial.time[0]) * np.arange(n) / (n - 1)
    period = float(grid[1] - grid[0])
    out = {}
    for role, values in channels.items():
        if role in ("position", "reference"):
            out[role] = scipy.interpolate.CubicSpline(trial.time, values)(grid)
        else:
            out[role] = np.interp(grid, trial.time, values)
    note = (
        f"{where}: the clock jitters ({c.describe()}): fitted on an even {1 / period:.6g} Hz "
        "grid of its mean spacing, onto which the recorded samples were resampled (position "
        "and reference by cubic spline, torques linearly), not on the recorded time stamps"
    )
    return period, out, [note]


def _unused(trial: Trial, channels: dict, controller, where: str) -> list[str]:
    """Notes on what the fit will not use, or use differently from what the log meant."""
    notes = []
    if trial.kind == "closed_loop" and not controller:
        notes.append(
            f"{where} is closed_loop but names no controller: fitted as open-loop playback "
            "of its recorded torque, with no feedback from the simulated position (an "
            "integrating plant drifts, and the inertia and friction absorb it); re-import it "
            "with the controller that made it (diffsim import --controller JSON)"
        )
    for role in trial.channels:
        if role in channels:
            continue
        base = role.rsplit(".", 1)[-1]
        why = "a recorded check, not an input" if base in _NOT_FITTED else "no fit uses this role"
        notes.append(f"{where}: channel {role!r} is not used by the fit ({why})")
    return notes


def window(trial: TrialData, start: float | None, end: float | None) -> TrialData:
    """The samples of `trial` from `start` to `end` [s from its first sample] (either None:
    that end of the trial); `InputError` if fewer than 50 samples remain."""
    check_window(start, end)
    n = len(trial)
    first = 0 if start is None else math.ceil(start / trial.sample_period - 1e-9)
    last = n if end is None else math.floor(end / trial.sample_period + 1e-9) + 1
    first, last = max(first, 0), min(last, n)
    if last - first < 50:
        raise InputError(
            f"trial {trial.name!r}: window {start if start is not None else ''}:"
            f"{end if end is not None else ''} keeps {max(last - first, 0)} of its {n} samples "
            f"({n * trial.sample_period:g} s); a fit needs at least 50",
            parameter="window",
        )
    cut = lambda x: None if x is None else x[first:last]
    return dataclasses.replace(
        trial,
        position=cut(trial.position),
        torque=cut(trial.torque),
        reference=cut(trial.reference),
        external=cut(trial.external),
        start=trial.start + first * trial.sample_period,
    )


def check_window(start: float | None, end: float | None) -> None:
    """`InputError` naming the window for times no trial has: NaN, inf or negative seconds,
    or a start not before the end (either may be None: that end of the trial)."""
    shown = f"{'' if start is None else f'{start:g}'}:{'' if end is None else f'{end:g}'}"
    for value in (start, end):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise InputError(f"window {shown}: times must be finite and >= 0", parameter="window")
    if start is not None and end is not None and not start < end:
        raise InputError(f"window {shown}: START must be before END", parameter="window")


def check_joint(trials: Sequence[TrialData]) -> str:
    """The joint kind all trials share; `InputError` if they differ."""
    kinds = {t.joint for t in trials}
    if len(kinds) != 1:
        raise InputError(f"trials mix joint kinds {sorted(kinds)}; fit one joint at a time")
    return kinds.pop()


def local_states(
    position: np.ndarray, sample_period: float, half_width: float = 0.02
) -> tuple[np.ndarray, np.ndarray]:
    """Position [rad or m] and velocity at every sample from a cubic fitted by least squares to
    the samples within `half_width` [s] either side (Savitzky-Golay; at the ends, the first or
    last window's cubic): robust to encoder steps, unlike a difference, and unbiased at a
    swing's extremum, unlike a low-pass filter's lag. Where shooting segments start."""
    half = max(3, round(half_width / sample_period))
    window = min(2 * half + 1, len(position) - (1 - len(position) % 2))
    order = min(3, window - 1)
    q = scipy.signal.savgol_filter(position, window, order, mode="interp")
    dq = scipy.signal.savgol_filter(
        position, window, order, deriv=1, delta=sample_period, mode="interp"
    )
    return q, dq


def initial_state(position: np.ndarray, sample_period: float) -> tuple[float, float]:
    """Position [rad or m] and velocity at the first sample (`local_states`)."""
    n = min(len(position), 4 * max(3, round(0.02 / sample_period)) + 1)
    q, dq = local_states(position[:n], sample_period)
    return float(q[0]), float(dq[0])


def noise_scale(position: np.ndarray, sample_period: float) -> float:
    """Standard deviation of the position noise [rad or m]: the spread of the signal about
    a local quadratic (second differences, median-based), floored at the quantisation step
    / sqrt 12."""
    d2 = np.diff(position, 2)
    # Second differences of white noise have variance 6 sigma^2; the MAD resists motion.
    sigma = 1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0)
    steps = np.abs(np.diff(position))
    steps = steps[steps > 0]
    quantum = float(np.min(steps)) if steps.size else 0.0
    floor = quantum / math.sqrt(12.0)
    return float(max(sigma, floor, 1e-12))
