"""Where a free swing is released: the samples before it fit no friction model.

A recorded release starts while the hand still holds or touches the arm: the hand raises it
(the largest deflection comes after the start), or brakes or pushes it through the first half
swing. From the release on, each half swing loses energy to friction alone, a loss that
changes slowly from one half swing to the next. So the fit starts at the largest deflection
(turning point), then one turning point later for as long as the half swing starting there
loses far more energy than the half swings after it (a braking hand), or gains energy (a
pushing one). The energy of a turning point at angle A from the equilibrium is 1 - cos A for a
pendulum (potential energy over m g l), A^2 without gravity.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._data import TrialData, local_states, noise_scale, window

# A half swing is touched by the hand when it loses more than this times the median fraction
# of energy of the (up to) `_AFTER` half swings after it: friction's loss fraction changes by
# some 30 % a half swing at most (Coulomb friction on a decaying swing), a hand's by far more.
_EXCESS = 1.5
_AFTER = 6
_MIN_TURNS = 4  # fewer turning points: not enough swings to judge; nothing is cut


@dataclasses.dataclass(frozen=True)
class Release:
    """The detected release of a free swing.

    Attributes:
        start: the first sample of the free swing.
        time: `start` in seconds from the trial's first sample.
        why: what was cut and why, for the user.
    """

    start: int
    time: float
    why: str


def turning_points(trial: TrialData) -> np.ndarray:
    """Samples where the smoothed velocity changes sign, with the first sample if the arm is
    (nearly) at rest there; tiny wiggles (within 10 noise sigma of the last turn) dropped."""
    q, dq = local_states(trial.position, trial.sample_period)
    turns = list(np.flatnonzero(np.diff(np.sign(dq)) != 0) + 1)
    if abs(dq[0]) < 0.05 * np.max(np.abs(dq)):
        turns.insert(0, 0)
    noise = noise_scale(trial.position, trial.sample_period)
    kept: list[int] = []
    for k in turns:
        if kept and abs(q[k] - q[kept[-1]]) < 10 * noise:
            continue  # a wiggle at the turn (noise, an encoder step), not a half swing
        kept.append(int(k))
    return np.asarray(kept, dtype=int)


def detect_release(trial: TrialData) -> Release | None:
    """The release of a free swing (see the module docstring); None when nothing is cut or
    there are too few swings to tell."""
    turns = turning_points(trial)
    if turns.size < _MIN_TURNS:
        return None
    q, _ = local_states(trial.position, trial.sample_period)
    angle = q[turns]
    middle = 0.5 * (angle[1:] + angle[:-1])
    # Friction shifts alternate midpoints either way: average neighbours before the median.
    equilibrium = float(np.median(0.5 * (middle[1:] + middle[:-1])))
    amplitude = np.abs(angle - equilibrium)
    energy = 1 - np.cos(amplitude) if trial.gravity else amplitude**2
    first = int(np.argmax(amplitude))
    reasons = []
    if first > 0:
        reasons.append(
            f"the largest deflection ({math.degrees(amplitude[first]):.4g} deg from the "
            f"equilibrium) comes {first} turning point(s) after the start: the hand raised it"
        )
    k = first
    while k + 2 < turns.size:
        lost = 1 - energy[k + 1 :] / energy[k:-1]
        later = np.median(lost[1 : 1 + _AFTER])
        if lost[0] < 0:
            reasons.append(
                f"the half swing from {turns[k] * trial.sample_period:.4g} s gains energy "
                f"({-100 * lost[0]:.3g} %): pushed"
            )
        elif lost[0] > _EXCESS * later:
            reasons.append(
                f"the half swing from {turns[k] * trial.sample_period:.4g} s loses "
                f"{100 * lost[0]:.3g} % of its energy, the next ones {100 * later:.3g} % "
                "(median): braked by the hand"
            )
        else:
            break
        k += 1
    start = int(turns[k])
    if not reasons:  # nothing before the largest deflection, and its half swing is free
        return None
    time = start * trial.sample_period
    why = (
        f"trial {trial.name!r}: free swing released at {time:.4g} s (detected): the "
        f"{time:.4g} s before it are cut, as " + "; ".join(reasons)
    )
    return Release(start, time, why)


def released(trial: TrialData) -> TrialData:
    """A free swing from its detected release on, with what was cut in its notes; any other
    trial (or a swing with nothing to cut) as it is."""
    if trial.kind != "free_swing":
        return trial
    release = detect_release(trial)
    if release is None:
        return trial
    kept = window(trial, release.time, None)
    return dataclasses.replace(kept, notes=(*kept.notes, release.why))
