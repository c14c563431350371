"""Float64 rows kept in a temporary file while a long log is read, so that a check over the
whole signal (a median spacing, the first gap, a column's range) and the writing of it take
constant memory: a block at a time, read back as often as a check needs (issue 20).

The file is an unnamed temporary (`tempfile.TemporaryFile`): it has no name to leave behind,
whatever ends the process.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator

import numpy as np

ROWS = 65536  # rows read back at a time


class Spill:
    """Rows of `width` float64 values, appended block by block and read back in blocks."""

    def __init__(self, width: int):
        self.width = width
        self.count = 0
        self._file = tempfile.TemporaryFile()  # noqa: SIM115 (closed by close() / with)

    def __enter__(self) -> Spill:
        return self

    def __exit__(self, *_) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    def add(self, rows: np.ndarray) -> None:
        """Append `rows` [n, width] (or [n] when width is 1)."""
        rows = np.ascontiguousarray(rows, dtype=np.float64).reshape(-1, self.width)
        self._file.seek(0, 2)
        self._file.write(rows.tobytes())
        self.count += rows.shape[0]

    def blocks(self, rows: int | None = None) -> Iterator[np.ndarray]:
        """The rows in order, [<= rows (default `ROWS`), width] at a time."""
        rows = rows or ROWS
        self._file.seek(0)
        left = self.count
        while left > 0:
            n = min(rows, left)
            block = np.frombuffer(self._file.read(8 * n * self.width), dtype=np.float64)
            left -= n
            yield block.reshape(n, self.width)

    def column(self, j: int, rows: int | None = None) -> Iterator[np.ndarray]:
        """Column `j` in blocks [<= rows]."""
        for block in self.blocks(rows):
            yield block[:, j].copy()

    def row(self, k: int) -> np.ndarray:
        """Row `k` [width]."""
        self._file.seek(8 * k * self.width)
        return np.frombuffer(self._file.read(8 * self.width), dtype=np.float64)
