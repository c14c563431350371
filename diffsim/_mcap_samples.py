"""A recording's messages read as they come: one channel's JSON samples into float64 columns
(`Samples`), or into a running summary of them in constant memory (`Running`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ._errors import InputError, found
from ._recording import check_period
from .importers.clock import Clock, median_spacing, streamed_clock
from .importers.spill import Spill

_ROWS = 65536  # samples parsed per block


def properties(channel_id: int, channels, schemas) -> list[str] | None:
    """The keys of a channel's messages: its JSON schema's properties, None if it has none."""
    channel = channels.get(channel_id)
    schema = None if channel is None else schemas.get(channel.schema_id)
    try:
        properties = json.loads(schema.data)["properties"]
    except (AttributeError, KeyError, TypeError, ValueError, RecursionError):
        return None
    return list(properties) if isinstance(properties, dict) else None


class Samples:
    """One channel's messages, parsed as they come into float64 rows of `keys` (its schema's
    properties), blocks of `_ROWS`: a long trial never exists as JSON text or Python floats.
    The first bad message is kept as the reason, raised only when a trial reads the channel."""

    def __init__(self, keys: list[str] | None):
        self.keys = keys
        self.count = 0
        self.error = None if keys is not None else "no JSON schema before its messages"
        self._rows: list[list[float]] = []
        self._blocks: list[np.ndarray] = []

    def add(self, data: bytes) -> None:
        k, self.count = self.count, self.count + 1
        if self.error is not None:
            return
        try:
            sample = json.loads(data)
            values = [sample[key] for key in self.keys]
        except KeyError as e:
            self.error = f"sample {k}: no {e.args[0]!r} in the message"
            return
        except (TypeError, ValueError, RecursionError) as e:
            self.error = f"sample {k}: bad message: {str(e) or type(e).__name__}"
            return
        if not all(type(v) in (float, int) for v in values):  # bool is not a number here
            self.error = f"sample {k}: a value is not a number: {found(values)}"
            return
        try:
            self._rows.append([float(v) for v in values])
        except OverflowError:  # an integer past 1e308
            self.error = f"sample {k}: a value is out of range"
            return
        if len(self._rows) == _ROWS:
            self._flush()

    def close(self) -> None:
        """Drop what is kept of the messages."""
        self._rows, self._blocks = [], []

    def _flush(self) -> None:
        if self._rows:
            self._take(np.array(self._rows, dtype=np.float64))
            self._rows = []

    def _take(self, block: np.ndarray) -> None:
        """Keep a block of rows [rows, keys]."""
        self._blocks.append(block)

    def columns(self, keys: list[str], where: str, path: Path) -> list[np.ndarray]:
        """The columns `keys` (a permutation of the schema's) [samples], each finite."""
        if self.error is not None:
            raise InputError(f"{where}, {self.error}", path=path)
        self._flush()
        blocks = self._blocks or [np.zeros((0, len(self.keys)))]
        self._blocks = []
        # Column by column: the blocks and one column at a time, never a second whole table.
        columns = [np.concatenate([b[:, self.keys.index(key)] for b in blocks]) for key in keys]
        del blocks
        # JSON from other writers may hold NaN or Infinity, which json.loads accepts.
        for key, column in zip(keys, columns, strict=True):
            bad = np.flatnonzero(~np.isfinite(column))
            if bad.size:
                raise InputError(
                    f"{where}, channel {key!r}, sample {bad[0]}: {column[bad[0]]} is not finite",
                    path=path,
                )
        return columns


class Running(Samples):
    """One channel's messages summarised as they come, in memory that does not grow with
    them: each key's range and first non-finite sample, the first time ("t") that does not
    increase, and the times themselves in a temporary file for the clock's checks. What
    `columns` and `diffsim._mcap._check_time` check of a whole trial, in the same order, with
    the same messages."""

    def __init__(self, keys: list[str] | None):
        super().__init__(keys)
        width = len(keys or ())
        self.low, self.high = np.full(width, np.inf), np.full(width, -np.inf)
        self._bad: list[tuple[int, float] | None] = [None] * width
        self._time = keys.index("t") if keys and "t" in keys else None
        self._spill = Spill(1)
        self._taken = 0  # samples in the blocks taken
        self.first = self.last = None  # time [s] of the first and last samples
        self._decrease: tuple[int, float, float] | None = None  # (sample, previous, time)

    def _take(self, block: np.ndarray) -> None:
        finite = np.isfinite(block)
        for j, ok in enumerate(finite.all(axis=0)):
            if not ok and self._bad[j] is None:
                i = int(np.flatnonzero(~finite[:, j])[0])
                self._bad[j] = (self._taken + i, float(block[i, j]))
        self.low = np.minimum(self.low, block.min(axis=0))
        self.high = np.maximum(self.high, block.max(axis=0))
        if self._time is not None:
            time = block[:, self._time]
            joined = time if self.last is None else np.concatenate(([self.last], time))
            base = self._taken - (self.last is not None)  # the sample of joined[0]
            bad = np.flatnonzero(~(np.diff(joined) > 0))
            if bad.size and self._decrease is None:
                i = int(bad[0])
                self._decrease = (base + i + 1, float(joined[i]), float(joined[i + 1]))
            self.first = float(time[0]) if self.first is None else self.first
            self.last = float(time[-1])
            self._spill.add(time)
        self._taken += block.shape[0]

    def summary(self, keys: list[str], where: str, path: Path) -> tuple[dict, Clock]:
        """(key -> (min, max), the clock of "t"), once every check of a trial has passed."""
        if self.error is not None:
            raise InputError(f"{where}, {self.error}", path=path)
        self._flush()
        for key in keys:
            bad = self._bad[self.keys.index(key)]
            if bad is not None:
                raise InputError(
                    f"{where}, channel {key!r}, sample {bad[0]}: {bad[1]} is not finite",
                    path=path,
                )
        if self._decrease is not None:
            k, previous, time = self._decrease
            raise InputError(
                f"{where}, sample {k}: time {time!r} s does not strictly increase "
                f"(previous sample: {previous!r} s)",
                path=path,
            )
        times = lambda: self._spill.column(0)  # noqa: E731
        period = median_spacing(times)
        check_period(period, where, path=path)
        clock = streamed_clock(times, period)
        ranges = {key: (float(self.low[j]), float(self.high[j])) for j, key in enumerate(self.keys)}
        return ranges, clock

    def close(self) -> None:
        super().close()
        self._spill.close()
