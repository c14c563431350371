"""Delimited text logs (CSV, TXT), read as a stream: a block of rows at a time, in memory that
does not grow with the file (the sample -> line map waits in a temporary file).

Lines are read one at a time and parsed in blocks of `_BLOCK` rows straight into float64
arrays; every check of the whole-file reader is kept, each naming the 1-based file line: the
delimiter (from the first 50 data lines), a header row, rows of one width (a preamble line that
parses as numbers gives itself away by its width), decimal commas, cells that are not numbers
or not finite.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .sources import finite_scale
from .spill import Spill

_DELIMITERS = (",", "\t", ";")  # else runs of whitespace
_SNIFF_LINES = 50  # data lines the delimiter is chosen from
_BLOCK = 65536  # rows parsed at once: a few MB of strings at most


class TextSource:
    """A delimited text log's columns `sources` (names or 0-based indices), as float64."""

    def __init__(self, path: Path, skip_rows: int, sources: Sequence[str]):
        self.path = path
        lines = _lines(path, skip_rows)
        head = list(itertools.islice(lines, _SNIFF_LINES))
        if not head:
            raise InputError(f"no data (after skipping {skip_rows} rows)", path=path)
        self.delimiter = _delimiter([line for _, line in head])
        first = self._split(head[0][1])
        self.header: list[str] | None = None
        if not all(_is_number(c) for c in first):
            self.header = [c.strip("\"'") for c in first]
            head = head[1:]
        self._rows = itertools.chain(head, lines)
        self._sources = list(sources)
        for source in self._sources:
            self._index(source)  # an unknown column is refused before any data is read
        self._lines = Spill(1)  # the file line of each sample, for `locate`

    def _split(self, line: str) -> list[str]:
        if self.delimiter is None:
            return line.split()
        return [c.strip() for c in line.split(self.delimiter)]

    def blocks(self) -> Iterator[dict[str, np.ndarray]]:
        """The columns `sources` [rows], a block of rows at a time, once: every check of a
        row made as its block is read, the file's own at the end (a header row without data
        rows, decimal commas)."""
        shape = _Shape(self.delimiter, self.path)
        wanted = {s: self._index(s) for s in self._sources}
        for block in _batched(self._rows, _BLOCK):
            cells = [(n, self._split(line)) for n, line in block]
            shape.check(cells)
            values = {s: self._parse(cells, j) for s, j in wanted.items()}
            self._lines.add(np.fromiter((n for n, _ in cells), np.float64, len(cells)))
            del block, cells  # else alive while the next block is read: twice the strings
            yield values
        if not self._lines.count:
            raise InputError("a header row but no data rows", path=self.path)
        shape.finish()

    def _parse(self, cells: list[tuple[int, list[str]]], j: int) -> np.ndarray:
        """Column `j` of a block; `InputError` at its first bad cell."""
        if j >= len(cells[0][1]):
            n, row = cells[0]
            raise InputError(
                f"{self._describe(j)}, line {n}: the row has only {len(row)} column(s)",
                path=self.path,
            )
        column = [row[j] for _, row in cells]
        try:
            out = np.fromiter(map(float, column), np.float64, len(column))
        except ValueError:  # find and name the cell
            for (n, _), cell in zip(cells, column, strict=True):
                if not _is_number(cell):
                    raise InputError(
                        f"{self._describe(j)}, line {n}: {cell!r} is not a number",
                        path=self.path,
                    ) from None
            raise
        bad = np.flatnonzero(~np.isfinite(out))
        if bad.size:
            n, cell = cells[bad[0]][0], column[bad[0]]
            raise InputError(
                f"{self._describe(j)}, line {n}: {cell!r} is not finite", path=self.path
            )
        return out

    def _index(self, source: str) -> int:
        if self.header is not None and source in self.header:
            return self.header.index(source)
        if source.isdigit():
            return int(source)
        if self.header is None:
            raise InputError(
                f"column {source!r}: the file has no header row, so give a 0-based column index",
                path=self.path,
            )
        raise InputError(
            f"no column {source!r} (columns: {', '.join(self.header)})", path=self.path
        )

    def _describe(self, j: int) -> str:
        if self.header is not None and j < len(self.header):
            return f"column {j} ({self.header[j]!r})"
        return f"column {j}"

    # -- the reader interface of diffsim._importers ------------------------------------------

    def describe(self, source: str) -> str:
        return self._describe(self._index(source))

    def close(self) -> None:
        """Drop the sample -> line map (a temporary file)."""
        self._lines.close()

    def locate(self, k: int) -> str:
        """The file line of sample `k` (of the blocks read)."""
        return f"line {int(self._lines.row(k)[0])}"

    def scale(self, text: str, role: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise InputError(
                f"{role}: scale {text!r} is not a number (named scales come from MAT files)",
                path=self.path,
            ) from None
        return finite_scale(value, text, role, self.path)

    def extra_metadata(self) -> dict[str, Any]:
        return {}


def _lines(path: Path, skip_rows: int) -> Iterator[tuple[int, str]]:
    """(1-based file line, text) of each data line: after `skip_rows`, not blank, not "#".
    Lines are those of `str.splitlines` (as the whole-file reader numbered them)."""
    n = 0
    try:
        with open(path, encoding="utf-8-sig") as f:  # -sig: drop a BOM from Excel
            for raw in f:
                for line in raw.splitlines():
                    n += 1
                    if n > skip_rows and line.strip() and not line.lstrip().startswith("#"):
                        yield n, line
    except (OSError, UnicodeDecodeError) as e:
        why = e.strerror if isinstance(e, OSError) and e.strerror else e
        raise InputError(f"cannot read as text (line {n + 1}): {why}", path=path) from None


class _Shape:
    """Checks across blocks: one width for every row, and no decimal commas."""

    def __init__(self, delimiter: str | None, path: Path):
        self.path = path
        self.first: tuple[int, int] | None = None  # (line, width) of the first data row
        # "0,25" in a one-column log split at its comma is two integer columns, "0" and "25":
        # a position of all zeros, silently. Told apart from a two-column integer log by the
        # fraction's leading zero ("0,05"), which an integer column never writes.
        self.integer_pairs = delimiter == ","
        self.leading_zero: tuple[int, list[str]] | None = None

    def check(self, cells: list[tuple[int, list[str]]]) -> None:
        if self.first is None:
            self.first = (cells[0][0], len(cells[0][1]))
            self.integer_pairs &= self.first[1] == 2
        line, width = self.first
        for n, row in cells:
            if len(row) != width:
                raise InputError(
                    f"line {n}: {len(row)} column(s), but line {line} has {width} "
                    "(lines above the data to skip? skip_rows)",
                    path=self.path,
                    parameter="skip_rows",
                )
        if self.integer_pairs:
            self.integer_pairs = all(c.lstrip("+-").isdigit() for _, row in cells for c in row)
        if self.integer_pairs and self.leading_zero is None:
            self.leading_zero = next(
                ((n, row) for n, row in cells if len(row[1]) > 1 and row[1].startswith("0")),
                None,
            )

    def finish(self) -> None:
        if self.integer_pairs and self.leading_zero is not None:
            n, (whole, fraction) = self.leading_zero
            raise InputError(
                f"line {n}: {whole},{fraction} looks like one number with a decimal comma; "
                "diffsim reads decimal points (convert the commas, or give the columns as "
                "tab-separated)",
                path=self.path,
            )


def _batched(items: Iterable, size: int) -> Iterator[list]:
    iterator = iter(items)
    while block := list(itertools.islice(iterator, size)):
        yield block


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _delimiter(lines: list[str]) -> str | None:
    """The delimiter that splits every sampled line into the same number of cells, preferring
    the one splitting most; None (runs of whitespace) if no delimiter appears."""
    best, best_count = None, 0
    for d in _DELIMITERS:
        counts = {line.count(d) for line in lines}
        if len(counts) == 1 and (count := counts.pop()) > best_count:
            best, best_count = d, count
    if best is None:  # ragged: take the delimiter of the first line, let the rows report it
        best = max(_DELIMITERS, key=lambda d: lines[0].count(d))
        best = best if lines[0].count(best) else None
    return best
