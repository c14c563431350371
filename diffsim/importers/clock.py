"""Sample clocks of imported logs: times that must increase, gaps, and jitter.

A hardware log's time stamps are rarely a perfect grid: a 500 Hz loop on a desktop OS wakes
a little early or late (jitter, a spread of the spacing about its median), and now and then
misses ticks (gaps, a spacing of at least `GAP_FACTOR` x the median). `import` reports both;
`identify` resamples a jittered trial onto its nominal grid (`identify._data`) and refuses a
trial with gaps.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Iterable, Iterator

import numpy as np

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
        gap_times: time[k] [s] of each gap; `gap_lengths` its spacing [s].
    """

    period: float
    jitter: float
    worst: float
    worst_at: int
    gaps: np.ndarray
    gap_times: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    gap_lengths: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))

    @property
    def jittered(self) -> bool:
        return self.worst > JITTER_TOLERANCE

    def describe(self) -> str:
        return (
            f"its spacing varies by {100 * self.jitter:.3g} % rms of the median "
            f"{self.period:.6g} s ({1 / self.period:.6g} Hz), at most "
            f"{100 * self.worst:.3g} % (sample {self.worst_at})"
        )


Times = Callable[[], Iterable[np.ndarray]]  # a fresh pass over a time channel, in blocks [s]


def clock(time: np.ndarray) -> Clock:
    """The `Clock` of strictly increasing times [samples >= 2]."""
    return streamed_clock(lambda: (np.asarray(time, dtype=np.float64),))


def streamed_clock(times: Times, period: float | None = None) -> Clock:
    """The `Clock` of a time channel read in blocks (`times()` starts a pass): what `clock`
    gives of the whole array, to the bit but for the jitter's last bits (a sum of block sums),
    in memory that does not grow with the channel (a few passes over it). `period`: the
    median spacing [s], when it is known already."""
    period = median_spacing(times) if period is None else period
    gaps, gap_times, gap_lengths = [], [], []
    worst, worst_at, squares, kept = -1.0, 0, 0.0, 0
    for k0, time, spacing in _spacings(times):
        g = np.flatnonzero(spacing > GAP_FACTOR * period)
        deviation = np.abs(spacing / period - 1.0)
        deviation[g] = 0.0
        j = int(np.argmax(deviation))
        if deviation[j] > worst:  # the first of equal maxima, as argmax of the whole
            worst, worst_at = float(deviation[j]), k0 + j + 1
        rest = np.delete(deviation, g)
        squares, kept = squares + float(np.sum(rest**2)), kept + rest.size
        if g.size:  # the lists grow with the gaps only
            gaps.append(g + k0)
            gap_times.append(time[g])
            gap_lengths.append(spacing[g])
    jitter = math.sqrt(squares / kept) if kept else 0.0
    return Clock(
        period,
        jitter,
        worst,
        worst_at,
        np.concatenate([np.zeros(0, np.int64), *gaps]),
        np.concatenate([np.zeros(0), *gap_times]),
        np.concatenate([np.zeros(0), *gap_lengths]),
    )


def _spacings(times: Times) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """(k0, time[k0 : k0 + m], spacing[k0 : k0 + m]) a block at a time, spacing[k] =
    time[k + 1] - time[k] across the blocks' joins (the same subtraction as np.diff's)."""
    k0, last = 0, None
    for block in times():
        block = np.asarray(block, dtype=np.float64).reshape(-1)
        if not block.size:
            continue
        joined = block if last is None else np.concatenate(([last], block))
        if joined.size > 1:
            yield k0, joined[:-1], np.diff(joined)
            k0 += joined.size - 1
        last = block[-1]


_EXACT = 1 << 20  # spacings selected among in memory at once (8 MB)
_SIGN = np.uint64(1 << 63)
_DIGIT = 16  # bits of the key resolved per pass


def median_spacing(times: Times) -> float:
    """np.median of the spacings of a time channel read in blocks, exactly: in memory up to
    `_EXACT` spacings, else by selecting on the floats' bits a pass at a time (most often
    two passes; at most four, for four 16-bit digits)."""
    n = sum(s.size for _, _, s in _spacings(times))
    if n <= _EXACT:
        return float(np.median(np.concatenate([s for _, _, s in _spacings(times)] or [[]])))
    low = _select(times, (n - 1) // 2)
    if n % 2:
        return low
    return float(np.mean(np.array([low, _select(times, n // 2)])))  # np.median's mean of two


def _select(times: Times, rank: int) -> float:
    """The spacing of 0-based `rank` in sorted order."""
    prefix, shift = np.uint64(0), 64
    while shift > 0:
        shift -= _DIGIT
        counts = np.zeros(1 << _DIGIT, np.int64)
        for keys in _keys_under(times, prefix, shift + _DIGIT):
            digit = (keys >> np.uint64(shift)) & np.uint64((1 << _DIGIT) - 1)
            counts += np.bincount(digit.astype(np.intp), minlength=1 << _DIGIT)
        below = np.cumsum(counts)
        b = int(np.searchsorted(below, rank, side="right"))
        rank -= int(below[b - 1]) if b else 0
        prefix = (prefix << np.uint64(_DIGIT)) | np.uint64(b)
        if counts[b] <= _EXACT:
            keys = np.concatenate(list(_keys_under(times, prefix, shift)))
            return float(np.partition(_floats(keys), rank)[rank])
    return float(_floats(np.array([prefix], np.uint64))[0])  # all of one value


def _keys_under(times: Times, prefix: np.uint64, shift: int) -> Iterator[np.ndarray]:
    """The sort keys of the spacings whose key's bits from `shift` up are `prefix`."""
    for _, _, spacing in _spacings(times):
        keys = _keys(spacing)
        yield keys if shift >= 64 else keys[(keys >> np.uint64(shift)) == prefix]


def _keys(values: np.ndarray) -> np.ndarray:
    """uint64 keys in the floats' order: the sign bit set on positives, all bits flipped on
    negatives."""
    u = np.ascontiguousarray(values, dtype=np.float64).view(np.uint64)
    return np.where(u & _SIGN, ~u, u | _SIGN)


def _floats(keys: np.ndarray) -> np.ndarray:
    return np.where(keys & _SIGN, keys ^ _SIGN, ~keys).view(np.float64)


def warn_of_clock(c: Clock, what: str, source) -> None:
    """Warn of gaps (the first one named) and of jitter in a time channel; `what` names it."""
    if c.gaps.size:
        k = int(c.gaps[0])
        length, at = float(c.gap_lengths[0]), float(c.gap_times[0])
        warnings.warn(
            f"{source.path}: {what}: a gap of {length:.6g} s "
            f"({length / c.period:.3g} x the median spacing {c.period:.6g} s) between "
            f"{source.locate(k)} (t = {at:.6g} s) and {source.locate(k + 1)}; "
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
