"""Logs from CSV, TXT and MAT files into a `Recording`, through a column mapping.

A channel spec `ROLE=SOURCE[*SCALE][:UNIT]` says where a role comes from and how to make it
SI: SI value = raw value * SCALE * factor(UNIT). SOURCE is a column name (files with a header
row), a 0-based column index, or a MAT variable; SCALE a number or (MAT files) a scalar
variable, e.g. `torque=vir*gtau` for EMPS, whose force is controller volts times N/V.

Every user mistake is an `InputError` on one line naming the file, the column or variable and
the row (the 1-based line of the file) or sample.
"""

from __future__ import annotations

import math
import os
import pickle
import signal
import subprocess
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import InputError
from ._recording import JOINTS, KINDS, Channel, Recording, Trial
from ._units import MAX_SAMPLE_RATE, role_unit, to_si
from .importers.clock import GAP_FACTOR, GapWarning, JitterWarning, checked_time, warn_of_clock  # noqa: F401
from .importers.ros2 import Ros2Source, is_bag
from .importers.sources import ChannelSpec, parse_channel, parse_source  # noqa: F401

_MAT_SUFFIXES = (".mat",)
_DELIMITERS = (",", "\t", ";")  # else runs of whitespace
# Degree steps of common incremental encoders (360 / counts per revolution): angles in degrees
# that are logged as rad show these quanta.
_DEGREE_STEPS = tuple(360.0 / n for n in (500, 1000, 1024, 2000, 2048, 4000, 4096, 8192, 10000))


class DegreesWarning(UserWarning):
    """An angle given as rad looks like degrees."""


def import_log(
    src: str | os.PathLike,
    *,
    kind: str,
    channels: Sequence[str],
    joint: str = "rotary",
    rate: float | None = None,
    skip_rows: int = 0,
    name: str | None = None,
    controller: Mapping[str, Any] | None = None,
    gravity: bool | None = None,
) -> Recording:
    """Read a CSV, TXT, MAT log or ROS 2 bag into a one-trial `Recording` in SI units.

    Args:
        src: the log. `.mat` is read with `scipy.io.loadmat`; anything else as delimited text
            (comma, tab, semicolon or whitespace, detected), with or without a header row;
            blank lines and lines starting with "#" are skipped. `.mcap`: a ROS 2 bag
            (`diffsim.importers.ros2`: SOURCE is TOPIC.FIELD[KEY], time from header.stamp).
        kind: the trial kind (`diffsim._recording.KINDS`).
        channels: channel specs `ROLE=SOURCE[*SCALE][:UNIT]` (`diffsim.importers.sources`);
            one may be `time=...` [s].
        joint: "rotary" (rad, N m) or "prismatic" (m, N).
        rate: sample rate [Hz] for logs without a time channel: t = k / rate.
        skip_rows: lines to drop from the top of a text file, before any header.
        name: the trial name; the file's stem if None.
        controller: what is known of the controller that produced the log (JSON-able), kept
            as the trial's "controller" metadata.
        gravity: whether gravity acts on the joint, kept as the trial's "gravity" metadata;
            None: decided by the kind (free swings and walking have it).

    Metadata of the trial: "source" (file name), "channels" (the specs), "scales" (role ->
    SCALE value used), "rate" (if given), "constants" (MAT files: every scalar variable),
    "gravity" (if given); bags: "time" (which clock), "topics", "resampled".

    Warns:
        DegreesWarning: a rotary position or reference taken as rad that looks like degrees.
        GapWarning: the time channel has gaps (the first one named).
        JitterWarning: the time channel's spacing varies (how much is said).
    """
    path = Path(src)
    bag = is_bag(path)
    specs = _check_arguments(kind, joint, rate, skip_rows, channels, bag=bag)
    source = Ros2Source(path, specs) if bag else _open(path, skip_rows)
    values = {s.role: source.column(s.source) for s in specs}
    _check_lengths(values, specs, source)
    scales = {s.role: source.scale(s.scale, s.role) for s in specs if s.scale is not None}
    for s in specs:
        factor = 1.0 if s.unit is None else to_si(s.unit)[1]
        with np.errstate(over="ignore"):  # checked just below, with the sample named
            values[s.role] = values[s.role] * scales.get(s.role, 1.0) * factor
        _check_finite(values[s.role], s, source)
    time_spec = next((s for s in specs if s.role == "time"), None)
    samples = values[specs[0].role].size
    clock_spec = time_spec or (specs[0] if bag else None)
    recorded = source.time() if bag and time_spec is None else values.pop("time", None)
    values.pop("time", None)
    time = checked_time(recorded, clock_spec, rate, source, samples)
    if clock_spec is not None:
        what = source.describe(clock_spec.source) + (" (its time)" if bag else "")
        warn_of_clock(time, what, source)
    for s in specs:
        if s.role in ("position", "reference") and joint == "rotary" and s.unit in (None, "rad"):
            _warn_if_degrees(values[s.role], s, path)
    metadata: dict[str, Any] = {
        "source": _utf8(path.name),
        "channels": [s.text for s in specs],
        "scales": scales,
    }
    if rate is not None:
        metadata["rate"] = float(rate)
    metadata.update(source.extra_metadata())
    if controller is not None:
        metadata["controller"] = dict(controller)
    if gravity is not None:
        metadata["gravity"] = bool(gravity)
    trial_channels = {r: Channel(v, role_unit(r, joint)) for r, v in values.items()}
    return Recording(
        (Trial(name or _utf8(path.stem), kind, joint, time, trial_channels, metadata),)
    )


def _check_arguments(kind, joint, rate, skip_rows, channels, *, bag=False) -> list[ChannelSpec]:
    if kind not in KINDS:
        raise InputError(f"unknown trial kind {kind!r} (known: {', '.join(KINDS)})")
    if joint not in JOINTS:
        raise InputError(f"unknown joint {joint!r} (known: {', '.join(JOINTS)})")
    if rate is not None and not (math.isfinite(rate) and rate > 0):
        raise InputError(f"the rate must be a positive number of Hz, got {rate}")
    if rate is not None and rate > MAX_SAMPLE_RATE:
        raise InputError(f"a rate of {rate:g} Hz is above {MAX_SAMPLE_RATE:g} Hz: a typo?")
    if skip_rows < 0:
        raise InputError(f"the rows to skip must be 0 or more, got {skip_rows}")
    specs = [parse_channel(c, joint=joint) for c in channels]
    if not [s for s in specs if s.role != "time"]:
        raise InputError("no channels mapped: give at least one ROLE=SOURCE besides time")
    roles = [s.role for s in specs]
    for role in roles:
        if roles.count(role) > 1:
            raise InputError(f"role {role!r} is mapped more than once")
    has_time = "time" in roles
    if has_time and rate is not None:
        raise InputError("give either a time channel or a rate, not both")
    if bag and rate is not None:
        raise InputError("a ROS 2 bag's time is its messages' stamps: give no rate")
    if not has_time and rate is None and not bag:
        raise InputError("no time: map a time channel (time=SOURCE) or give a rate in Hz")
    return specs


def _open(path: Path, skip_rows: int):
    if path.suffix.lower() in _MAT_SUFFIXES:
        return _MatSource(path)
    return _TextSource(path, skip_rows)


def _check_lengths(values: dict[str, np.ndarray], specs: list[ChannelSpec], source) -> None:
    first = specs[0]
    for s in specs[1:]:
        if values[s.role].size != values[first.role].size:
            raise InputError(
                f"{s.role} ({source.describe(s.source)}) has {values[s.role].size} samples, "
                f"{first.role} ({source.describe(first.source)}) has {values[first.role].size}",
                path=source.path,
            )
    if values[first.role].size < 2:
        raise InputError(f"{values[first.role].size} sample(s); a trial needs 2", path=source.path)


def _check_finite(values: np.ndarray, spec: ChannelSpec, source) -> None:
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"{source.describe(spec.source)}, {source.locate(k)}: {spec.text} gives "
            f"{values[k]} (overflow)",
            path=source.path,
        )


def _warn_if_degrees(angle: np.ndarray, spec: ChannelSpec, path: Path) -> None:
    span = float(np.ptp(angle))
    steps = np.abs(np.diff(angle))
    steps = steps[steps > 0]
    quantum = float(steps.min()) if steps.size else 0.0
    on_degree_grid = any(
        math.isclose(quantum, q, rel_tol=1e-6) and np.allclose(steps / q, np.round(steps / q))
        for q in _DEGREE_STEPS
    )
    if span > 8 * math.pi or on_degree_grid:
        why = (
            f"it spans {span:.4g} rad"
            if span > 8 * math.pi
            else f"it moves in steps of {quantum:g}"
        )
        warnings.warn(
            f"{path}: {spec.role} ({spec.text}) is taken as rad, but {why}: degrees? "
            f"If so, add the unit: {spec.role}={spec.source}:deg",
            DegreesWarning,
            stacklevel=3,
        )


class _TextSource:
    """A delimited text log: cells as strings, each data row with its 1-based file line."""

    def __init__(self, path: Path, skip_rows: int):
        self.path = path
        try:
            text = path.read_text(encoding="utf-8-sig")  # -sig: drop a BOM from Excel
        except (OSError, UnicodeDecodeError) as e:
            raise InputError(f"cannot read as text: {e}", path=path) from None
        lines = [
            (n, line)
            for n, line in enumerate(text.splitlines()[skip_rows:], start=skip_rows + 1)
            if line.strip() and not line.lstrip().startswith("#")
        ]
        if not lines:
            raise InputError(f"no data (after skipping {skip_rows} rows)", path=path)
        self.delimiter = _delimiter([line for _, line in lines[:50]])
        rows = [(n, self._split(line)) for n, line in lines]
        self.header: list[str] | None = None
        if not all(_is_number(c) for c in rows[0][1]):
            self.header = [c.strip("\"'") for c in rows[0][1]]
            rows = rows[1:]
        if not rows:
            raise InputError("a header row but no data rows", path=path)
        _check_rectangular(rows, path)
        _check_decimal_commas(rows, self.delimiter, path)
        self.lines = [n for n, _ in rows]
        self.rows = [cells for _, cells in rows]
        self.samples = len(rows)

    def _split(self, line: str) -> list[str]:
        if self.delimiter is None:
            return line.split()
        return [c.strip() for c in line.split(self.delimiter)]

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

    def describe(self, source: str) -> str:
        j = self._index(source)
        if self.header is not None and j < len(self.header):
            return f"column {j} ({self.header[j]!r})"
        return f"column {j}"

    def locate(self, k: int) -> str:
        return f"line {self.lines[k]}"

    def column(self, source: str) -> np.ndarray:
        """The column's values as float64 [samples]; `InputError` at the first bad cell."""
        j = self._index(source)
        where = self.describe(source)
        out = np.empty(self.samples)
        for k, cells in enumerate(self.rows):
            if j >= len(cells):
                raise InputError(
                    f"{where}, {self.locate(k)}: the row has only {len(cells)} column(s)",
                    path=self.path,
                )
            try:
                out[k] = float(cells[j])
            except ValueError:
                raise InputError(
                    f"{where}, {self.locate(k)}: {cells[j]!r} is not a number", path=self.path
                ) from None
            if not math.isfinite(out[k]):
                raise InputError(
                    f"{where}, {self.locate(k)}: {cells[j]!r} is not finite", path=self.path
                )
        return out

    def scale(self, text: str, role: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise InputError(
                f"{role}: scale {text!r} is not a number (named scales come from MAT files)",
                path=self.path,
            ) from None
        return _finite_scale(value, text, role, self.path)

    def extra_metadata(self) -> dict[str, Any]:
        return {}


class _MatSource:
    """A MATLAB file (v4 to v7.2, as `scipy.io.loadmat` reads): each variable a vector."""

    def __init__(self, path: Path):
        self.path = path
        self.variables = _load_mat(path)
        if not self.variables:
            raise InputError("no variables in the MAT file", path=path)

    def describe(self, source: str) -> str:
        return f"variable {source!r}"

    def locate(self, k: int) -> str:
        return f"sample {k}"

    def column(self, source: str) -> np.ndarray:
        """The variable (a vector; a struct's field `log.q`; a column `data[1]` of a 2-D
        variable) as float64 [samples]; `InputError` if absent, not numeric, not finite."""
        where = parse_source(source)
        if where.name not in self.variables:
            raise InputError(
                f"no variable {where.name!r} (variables: {', '.join(sorted(self.variables))})",
                path=self.path,
            )
        value = self.variables[where.name]
        for depth, field in enumerate(where.fields):
            value = _mat_field(value, field, ".".join((where.name, *where.fields[:depth])), self)
        value = np.asarray(value)
        base = source if where.key is None else source[: source.rindex("[")]
        if value.dtype.kind not in "biuf":
            raise InputError(
                f"variable {base!r} is {value.dtype}, not a numeric vector", path=self.path
            )
        if where.key is not None:
            value = _mat_column(value, where, base, self)
        if value.squeeze().ndim > 1:
            columns = f"{base}[0] .. {base}[{value.shape[1] - 1}]"
            raise InputError(
                f"variable {base!r} has shape {value.shape}, not a numeric vector: pick a "
                f"column, {columns}",
                path=self.path,
            )
        out = value.astype(np.float64).reshape(-1)
        bad = np.flatnonzero(~np.isfinite(out))
        if bad.size:
            k = int(bad[0])
            raise InputError(
                f"variable {source!r}, {self.locate(k)}: {out[k]} is not finite", path=self.path
            )
        return out

    def scale(self, text: str, role: str) -> float:
        try:
            return _finite_scale(float(text), text, role, self.path)
        except ValueError:
            pass
        constants = self.constants()
        if text not in constants:
            raise InputError(
                f"{role}: scale {text!r} is neither a number nor a scalar variable "
                f"(scalars: {', '.join(sorted(constants)) or 'none'})",
                path=self.path,
            )
        return _finite_scale(constants[text], text, role, self.path)

    def constants(self) -> dict[str, float]:
        """Every numeric variable holding one value (gains, drive constants) [their units]."""
        return {
            k: float(np.asarray(v).reshape(-1)[0])
            for k, v in self.variables.items()
            if np.asarray(v).dtype.kind in "biuf" and np.asarray(v).size == 1
        }

    def extra_metadata(self) -> dict[str, Any]:
        return {"constants": self.constants()}


# scipy raises ValueError, TypeError, NotImplementedError (v7.3), MatReadError, ... for a file
# that is not a MAT file it can read; to the user they are all "cannot read".
_LOADMAT = """
import pickle, sys
import scipy.io
try:
    variables = scipy.io.loadmat(sys.argv[1])
except Exception as e:
    sys.stderr.write("\\n" + (str(e) or type(e).__name__).replace("\\n", " "))
    sys.exit(1)
out = {k: v for k, v in variables.items() if not k.startswith("__")}
sys.stdout.buffer.write(pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL))
"""


def _load_mat(path: Path) -> dict[str, Any]:
    """The variables of a MAT file, read by `scipy.io.loadmat` in a child process.

    scipy's MAT v5 reader is C code that some corrupt headers crash (a segmentation fault on a
    flipped type or complex flag, found by tests/test_reader_properties.py); in a child the
    crash is an `InputError`, not the end of diffsim. Costs a few tenths of a second.

    The child runs isolated (`-I`: no current directory, script directory, user site or
    PYTHON* variables on its path) from the interpreter's own directory: a `pickle.py` or
    `scipy/` planted beside the data or in the working directory is never imported.
    """
    child = subprocess.run(
        [sys.executable, "-I", "-c", _LOADMAT, os.path.abspath(path)],
        capture_output=True,
        check=False,
        cwd=os.path.dirname(os.path.abspath(sys.executable)),
    )
    if child.returncode < 0:
        name = signal.Signals(-child.returncode).name
        raise InputError(
            f"not a MAT file scipy can read: its reader crashed ({name}): a corrupt file?",
            path=path,
        )
    if child.returncode != 0:
        lines = child.stderr.decode(errors="replace").strip().splitlines() or ["no reason"]
        raise InputError(f"not a MAT file scipy can read: {lines[-1]}", path=path)
    return pickle.loads(child.stdout)  # our own child's pickle of scipy's arrays


def _utf8(name: str) -> str:
    """A file name's bytes that are not UTF-8 (a Latin-1 name: lone surrogates in Python) as
    U+FFFD: a recording's names and metadata are UTF-8 text."""
    return name.encode("utf-8", "surrogateescape").decode("utf-8", "replace")


def _mat_field(value, field: str, parent: str, source: _MatSource):
    """Field `field` of the MAT struct `value` (scipy's 1 x 1 structured array)."""
    value = np.asarray(value)
    names = value.dtype.names or ()
    if field not in names:
        have = f"fields: {', '.join(names)}" if names else f"a {value.dtype} array, not a struct"
        raise InputError(f"{parent!r} has no field {field!r} ({have})", path=source.path)
    inner = value[field].reshape(-1)
    return inner[0] if inner.dtype == object and inner.size == 1 else value[field]


def _mat_column(value: np.ndarray, where, base: str, source: _MatSource) -> np.ndarray:
    """Column `where.key` (0-based) of a samples x columns variable."""
    if where.index is None:
        raise InputError(
            f"{where.text!r}: [{where.key}] is not a column index (0-based number)",
            path=source.path,
        )
    if value.ndim != 2:
        raise InputError(
            f"{where.text!r}: {base!r} has shape {value.shape}, not samples x columns",
            path=source.path,
        )
    if where.index >= value.shape[1]:
        raise InputError(
            f"{where.text!r}: column {where.index} is out of range: {base!r} is "
            f"{value.shape[0]} x {value.shape[1]} (columns 0 to {value.shape[1] - 1})",
            path=source.path,
        )
    return value[:, where.index]


def _finite_scale(value: float, text: str, role: str, path: Path) -> float:
    if not math.isfinite(value):
        raise InputError(f"{role}: scale {text!r} is not finite", path=path)
    return value


def _check_rectangular(rows: list[tuple[int, list[str]]], path: Path) -> None:
    # A preamble line that happens to parse as numbers (the pendulum's "90, 1000, 5") would
    # otherwise become a silent first sample; its width gives it away.
    first, width = rows[0][0], len(rows[0][1])
    for n, cells in rows:
        if len(cells) != width:
            raise InputError(
                f"line {n}: {len(cells)} column(s), but line {first} has {width} "
                "(lines above the data to skip? skip_rows)",
                path=path,
                parameter="skip_rows",
            )


def _check_decimal_commas(rows: list[tuple[int, list[str]]], delimiter, path: Path) -> None:
    # "0,25" in a one-column log split at its comma is two integer columns, "0" and "25":
    # a position of all zeros, silently. Told apart from a two-column integer log by the
    # fraction's leading zero ("0,05"), which an integer column never writes.
    if delimiter != "," or any(len(cells) != 2 for _, cells in rows):
        return
    cells = [c for _, row in rows for c in row]
    if any(not c.lstrip("+-").isdigit() for c in cells):
        return
    n, (whole, fraction) = next(
        ((n, row) for n, row in rows if len(row[1]) > 1 and row[1].startswith("0")), (0, ("", ""))
    )
    if n:
        raise InputError(
            f"line {n}: {whole},{fraction} looks like one number with a decimal comma; diffsim "
            "reads decimal points (convert the commas, or give the columns as tab-separated)",
            path=path,
        )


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
