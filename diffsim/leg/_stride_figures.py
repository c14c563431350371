"""Per-stride gait figures of a walking trial: stride time, stance share, peak knee flexion.

A stride runs from the controller's heel strike (touchdown -> early stance) to the next. Its
stance share is 1 - the longest run with the vertical GRF at or under `STANCE_FORCE` (the
swing): heel/toe contact chatters in stance in runs under 50 ms, which a plain count of the
samples under the threshold would add to the swing.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._reference_gait import STANCE_FORCE
from ._walking_controller import EARLY_STANCE, TOUCHDOWN


@dataclasses.dataclass(frozen=True)
class StrideFigures:
    """One row per complete stride: start [s] (the heel strike), period [s], stance [1]
    (share of the stride), peak_knee [rad] (largest knee flexion in the stride)."""

    start: np.ndarray
    period: np.ndarray
    stance: np.ndarray
    peak_knee: np.ndarray

    def table(self) -> str:
        """A markdown table, one line per stride (knee in degrees)."""
        lines = ["| stride | start [s] | stride [s] | stance [1] | peak knee [deg] |"]
        lines.append("|---|---|---|---|---|")
        rows = zip(self.start, self.period, self.stance, np.rad2deg(self.peak_knee), strict=True)
        for k, (start, period, stance, knee) in enumerate(rows, 1):
            lines.append(f"| {k} | {start:.3f} | {period:.3f} | {stance:.3f} | {knee:.1f} |")
        return "\n".join(lines)


def heel_strikes(state: np.ndarray) -> np.ndarray:
    """Sample indices where the controller `state` goes from touchdown to early stance."""
    state = np.asarray(state)
    return np.flatnonzero((state[1:] == EARLY_STANCE) & (state[:-1] == TOUCHDOWN)) + 1


def _longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of True in `flags` (0 if none)."""
    edges = np.diff(np.concatenate([[0], flags.astype(int), [0]]))
    runs = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    return int(runs.max()) if len(runs) else 0


def stride_figures(state, grf, knee, sample_period: float) -> StrideFigures:
    """The figures of every complete stride, from the controller state [time] (indices into
    `STATES`), vertical GRF [N], knee angle [rad] and the sample period [s]; no rows if fewer
    than two heel strikes."""
    grf, knee = np.asarray(grf), np.asarray(knee)
    starts = heel_strikes(state)
    rows = []
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        stance = 1.0 - _longest_run(grf[a:b] <= STANCE_FORCE) / (b - a)
        rows.append((a * sample_period, (b - a) * sample_period, stance, np.max(knee[a:b])))
    columns = np.array(rows, dtype=float).reshape(-1, 4).T
    return StrideFigures(*columns)


def trial_stride_figures(trial) -> StrideFigures:
    """`stride_figures` of a walking `diffsim.Trial` (`simulate_walking`'s channels)."""
    return stride_figures(
        trial["controller.phase"], trial["grf"], trial["knee.position"], trial.sample_period
    )
