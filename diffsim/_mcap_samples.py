"""A recording's messages read as they come: one channel's JSON samples into float64 columns."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ._errors import InputError, found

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
            self._blocks.append(np.array(self._rows, dtype=np.float64))
            self._rows = []

    def columns(self, keys: list[str], where: str, path: Path) -> list[np.ndarray]:
        """The columns `keys` (a permutation of the schema's) [samples], each finite."""
        if self.error is not None:
            raise InputError(f"{where}, {self.error}", path=path)
        rows = np.array(self._rows, dtype=np.float64).reshape(-1, len(self.keys))
        blocks, self._blocks, self._rows = [*self._blocks, rows], [], []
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
