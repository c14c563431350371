"""Sample clocks of imported logs: times that must increase, gaps, and jitter.

A hardware log's time stamps are rarely a perfect grid: a 500 Hz loop on a desktop OS wakes
a little early or late (jitter, a spread of the spacing about its median), and now and then
misses ticks (gaps, a spacing of at least `GAP_FACTOR` x the median). `import` reports both;
`identify` resamples a jittered trial onto its nominal grid (`identify._data`) and refuses a
trial with gaps.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from .._errors import InputError
from .._recording import check_spacing

GAP_FACTOR = 1.5  # as `diffsim inspect` counts gaps: a dropped sample at least
# Spacings within 0.1 % of the median are a grid (float rounding of k / rate, a quartz
# clock): below this no one is told of jitter, and identify fits the samples as they are.
JITTER_TOLERANCE = 1e-3


class GapWarning(UserWarning):
    """The time channel has a gap: a spacing above `GAP_FACTOR` x its median."""


class JitterWarning(UserWarning):
    """The time channel's spacing varies by more than `JITTER_TOLERANCE` of its median."""


@dataclasses.dataclass(frozen=True)
class Clock:
    """How evenly a time channel [s] ticks.

    Attributes:
        period: the median spacing [s].
        jitter: rms of the spacings' deviation from `period`, as a fraction of it (gaps left
            out).
        worst: the largest such deviation (a fraction), gaps left out; `worst_at` its sample
            (the later of the two).
        gaps: indices k where time[k + 1] - time[k] > GAP_FACTOR x period.
    """

    period: float
    jitter: float
    worst: float
    worst_at: int
    gaps: np.ndarray

    @property
    def jittered(self) -> bool:
        return self.worst > JITTER_TOLERANCE

    def describe(self) -> str:
        return (
            f"its spacing varies by {100 * self.jitter:.3g} % rms of the median "
            f"{self.period:.6g} s ({1 / self.period:.6g} Hz), at most "
            f"{100 * self.worst:.3g} % (sample {self.worst_at})"
        )


def clock(time: np.ndarray) -> Clock:
    """The `Clock` of strictly increasing times [samples >= 2]."""
    spacing = np.diff(np.asarray(time, dtype=np.float64))
    period = float(np.median(spacing))
    gaps = np.flatnonzero(spacing > GAP_FACTOR * period)
    deviation = np.abs(spacing / period - 1.0)
    deviation[gaps] = 0.0
    worst = int(np.argmax(deviation))
    kept = np.delete(deviation, gaps)
    jitter = float(np.sqrt(np.mean(kept**2))) if kept.size else 0.0
    return Clock(period, jitter, float(deviation[worst]), worst + 1, gaps)


def checked_time(time, spec, rate: float | None, source, samples: int) -> np.ndarray:
    """Sample times [s]: the time channel, checked to strictly increase, or k / rate."""
    if time is None:
        return np.arange(samples) / rate
    steps = np.diff(time)
    bad = np.flatnonzero(~(steps > 0))
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(
            f"{source.describe(spec.source)}, {source.locate(k)}: time {float(time[k])!r} s does not "
            f"strictly increase (previous sample: {float(time[k - 1])!r} s)",
            path=source.path,
        )
    check_spacing(time, source.describe(spec.source), path=source.path)
    return time


def warn_of_clock(time: np.ndarray, what: str, source) -> None:
    """Warn of gaps (the first one named) and of jitter in a time channel; `what` names it."""
    c = clock(time)
    spacing = np.diff(time)
    if c.gaps.size:
        k = int(c.gaps[0])
        warnings.warn(
            f"{source.path}: {what}: a gap of {spacing[k]:.6g} s "
            f"({spacing[k] / c.period:.3g} x the median spacing {c.period:.6g} s) between "
            f"{source.locate(k)} (t = {time[k]:.6g} s) and {source.locate(k + 1)}; "
            f"{c.gaps.size} gap(s) in all (diffsim inspect lists them)",
            GapWarning,
            stacklevel=3,
        )
    if c.jittered:
        warnings.warn(
            f"{source.path}: {what}: the clock jitters: {c.describe()}; identify resamples "
            "the trial onto an even grid",
            JitterWarning,
            stacklevel=3,
        )
