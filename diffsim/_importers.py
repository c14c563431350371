"""Logs from CSV, TXT and MAT files into a `Recording`, through a column mapping.

A channel spec `ROLE=SOURCE[*SCALE][:UNIT]` says where a role comes from and how to make it
SI: SI value = raw value * SCALE * factor(UNIT). SOURCE is a column name (files with a header
row), a 0-based column index, or a MAT variable; SCALE a number or (MAT files) a scalar
variable, e.g. `torque=vir*gtau` for EMPS, whose force is controller volts times N/V.

Every user mistake is an `InputError` on one line naming the file, the column or variable and
the row (the 1-based line of the file) or sample.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import InputError
from ._mcap import TrialBlocks, write_trials
from ._recording import JOINTS, KINDS, Channel, Recording, Trial, check_period
from ._units import MAX_SAMPLE_RATE, role_unit, to_si
from .importers.clock import (  # noqa: F401 (GAP_FACTOR and the warnings: the API's names)
    GAP_FACTOR,
    Clock,
    GapWarning,
    JitterWarning,
    median_spacing,
    streamed_clock,
    warn_of_clock,
)
from .importers.mat import MatSource
from .importers.ros2 import Ros2Source, is_bag
from .importers.sources import ChannelSpec, parse_channel, parse_source  # noqa: F401
from .importers.spill import Spill
from .importers.text import TextSource

_MAT_SUFFIXES = (".mat",)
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
    log = _read_log(Path(src), _Options(kind, tuple(channels), joint, rate, skip_rows, name))
    with log:
        trial = log.trial(controller, gravity)
        columns = [np.concatenate(c) for c in zip(*trial.blocks(), strict=True)]
    values = {r: Channel(c, u) for (r, u), c in zip(trial.units.items(), columns[1:], strict=True)}
    return Recording(
        (Trial(trial.name, trial.kind, trial.joint, columns[0], values, trial.metadata),)
    )


def import_log_to(
    output: str | os.PathLike,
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
    force: bool = False,
) -> TrialBlocks:
    """`import_log` written straight to a recording at `output` (`write_recording`, `force`
    as its), in memory that does not grow with the log: read, checked and written a block of
    rows at a time (the values wait in a temporary file between the checks and the writing).
    Returns the trial written (its `blocks` no longer readable)."""
    log = _read_log(Path(src), _Options(kind, tuple(channels), joint, rate, skip_rows, name))
    with log:
        trial = log.trial(controller, gravity)
        write_trials(output, [trial], {}, force=force)
    return trial


@dataclasses.dataclass(frozen=True)
class _Options:
    """What `import_log` is asked for (its arguments but the source and the metadata)."""

    kind: str
    channels: tuple[str, ...]
    joint: str
    rate: float | None
    skip_rows: int
    name: str | None


@dataclasses.dataclass(frozen=True)
class _Log:
    """A log read and checked: its raw columns (the specs' order, then a bag's own time) in a
    temporary file, and what turns them into SI values."""

    path: Path
    options: _Options
    specs: tuple[ChannelSpec, ...]
    source: Any
    raw: Spill
    scales: dict[str, float]
    clock: Clock | None
    period: float
    first: float
    last: float

    def __enter__(self) -> _Log:
        return self

    def __exit__(self, *_) -> None:
        _close(self.raw, self.source)

    def values(self) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        """(first sample, role -> SI values [rows], "time" included) a block at a time."""
        return _si_blocks(self.raw, self.specs, self.scales, self.options.rate)

    def trial(self, controller, gravity) -> TrialBlocks:
        o = self.options
        roles = [s.role for s in self.specs if s.role != "time"]
        metadata: dict[str, Any] = {
            "source": _utf8(self.path.name),
            "channels": [s.text for s in self.specs],
            "scales": self.scales,
        }
        if o.rate is not None:
            metadata["rate"] = float(o.rate)
        metadata.update(self.source.extra_metadata())
        if controller is not None:
            metadata["controller"] = dict(controller)
        if gravity is not None:
            metadata["gravity"] = bool(gravity)
        return TrialBlocks(
            name=o.name or _utf8(self.path.stem),
            kind=o.kind,
            joint=o.joint,
            units={r: role_unit(r, o.joint) for r in roles},
            metadata=metadata,
            samples=self.raw.count,
            period=self.period,
            first=self.first,
            last=self.last,
            blocks=lambda: ([v["time"], *(v[r] for r in roles)] for _, v in self.values()),
        )


def _read_log(path: Path, o: _Options) -> _Log:
    """Read the log into a temporary file of raw columns and make every check of it, in the
    order a whole-file reader made them: the cells, the lengths, the scales, the SI values,
    the time; then warn of the clock and of degrees."""
    bag = is_bag(path)
    specs = _check_arguments(o.kind, o.joint, o.rate, o.skip_rows, o.channels, bag=bag)
    source = Ros2Source(path, specs) if bag else _open(path, o.skip_rows, specs)
    own_time = bag and not any(s.role == "time" for s in specs)  # a bag's stamps
    raw = Spill(len(specs) + own_time)
    try:
        for block in _source_blocks(source, specs):
            _check_lengths(block, specs, source)
            columns = [block[s.role] for s in specs]
            raw.add(np.column_stack([*columns, source.time()] if own_time else columns))
        if raw.count < 2:
            raise InputError(f"{raw.count} sample(s); a trial needs 2", path=source.path)
        scales = {s.role: source.scale(s.scale, s.role) for s in specs if s.scale is not None}
        checks = _Checks(specs, o.joint)
        for k0, values in _si_blocks(raw, specs, scales, o.rate):
            checks.add(k0, values)
        time_spec = next((s for s in specs if s.role == "time"), None)
        clock_spec = time_spec or (specs[0] if bag else None)
        period, clock = checks.finish(raw, specs, scales, o.rate, source, clock_spec)
        if clock is not None:
            what = source.describe(clock_spec.source) + (" (its time)" if bag else "")
            warn_of_clock(clock, what, source)
        checks.warn_of_degrees(path)
    except BaseException:
        _close(raw, source)
        raise
    return _Log(
        path, o, tuple(specs), source, raw, scales, clock, period, checks.first, checks.last
    )


def _close(raw: Spill, source) -> None:
    """Remove the temporary files of a log read: its raw columns, a text file's line map."""
    raw.close()
    if isinstance(source, TextSource):
        source.close()


def _source_blocks(source, specs) -> Iterator[dict[str, np.ndarray]]:
    """role -> raw values [rows], a block at a time (text), or once, whole (MAT, bags)."""
    if isinstance(source, TextSource):
        for block in source.blocks():
            yield {s.role: block[s.source] for s in specs}
    else:
        yield {s.role: source.column(s.source) for s in specs}


def _si_blocks(raw: Spill, specs, scales, rate) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
    """(first sample, role -> SI values [rows]) a block at a time; "time" is the time
    channel, a bag's own time or k / rate."""
    k0 = 0
    for block in raw.blocks():
        values = {}
        for j, s in enumerate(specs):
            factor = 1.0 if s.unit is None else to_si(s.unit)[1]
            with np.errstate(over="ignore"):  # checked by _Checks, with the sample named
                values[s.role] = block[:, j] * scales.get(s.role, 1.0) * factor
        if "time" not in values:
            n = block.shape[0]
            own = raw.width > len(specs)  # a bag's stamps, else t = k / rate
            values["time"] = block[:, -1].copy() if own else np.arange(k0, k0 + n) / rate
        yield k0, values
        k0 += block.shape[0]


class _Checks:
    """What is checked of a log's SI values over all of it, a block at a time: each channel's
    first value that is not finite, the first time that does not increase, the first and last
    times, and what tells degrees logged as rad (an angle's range and its steps)."""

    def __init__(self, specs: Sequence[ChannelSpec], joint: str):
        self.overflow: dict[str, tuple[int, float]] = {}
        self.decrease: tuple[int, float, float] | None = None  # (sample, previous, time)
        self.first = self.last = None
        self.angles = {
            s.role: _Angle(s)
            for s in specs
            if s.role in ("position", "reference") and joint == "rotary" and s.unit in (None, "rad")
        }

    def add(self, k0: int, values: dict[str, np.ndarray]) -> None:
        for role, v in values.items():
            bad = np.flatnonzero(~np.isfinite(v))
            if bad.size and role not in self.overflow:
                self.overflow[role] = (k0 + int(bad[0]), float(v[bad[0]]))
        time = values["time"]
        joined = time if self.last is None else np.concatenate(([self.last], time))
        bad = np.flatnonzero(~(np.diff(joined) > 0))
        if bad.size and self.decrease is None:
            i, base = int(bad[0]), k0 - (self.last is not None)  # base: the sample of joined[0]
            self.decrease = (base + i + 1, float(joined[i]), float(joined[i + 1]))
        self.first = float(time[0]) if self.first is None else self.first
        self.last = float(time[-1])
        for role, angle in self.angles.items():
            angle.add(values[role])

    def finish(self, raw, specs, scales, rate, source, clock_spec) -> tuple[float, Clock | None]:
        """(the median spacing [s], the clock of a recorded time or None): `InputError` on a
        value that overflowed (the first channel's, in the specs' order), then on a time that
        does not increase or whose median spacing is no sample rate."""
        for s in specs:
            if s.role in self.overflow:
                k, value = self.overflow[s.role]
                raise InputError(
                    f"{source.describe(s.source)}, {source.locate(k)}: {s.text} gives "
                    f"{value} (overflow)",
                    path=source.path,
                )
        times = lambda: (v["time"] for _, v in _si_blocks(raw, specs, scales, rate))  # noqa: E731
        if clock_spec is None:  # t = k / rate
            return median_spacing(times), None
        where = source.describe(clock_spec.source)
        if self.decrease is not None:
            k, previous, time = self.decrease
            raise InputError(
                f"{where}, {source.locate(k)}: time {time!r} s does not strictly increase "
                f"(previous sample: {previous!r} s)",
                path=source.path,
            )
        period = median_spacing(times)
        check_period(period, where, path=source.path)
        return period, streamed_clock(times, period)

    def warn_of_degrees(self, path: Path) -> None:
        for angle in self.angles.values():
            angle.warn(path)


class _Angle:
    """A rotary angle given as rad, watched for degrees: its range and its smallest step,
    and for each encoder's degree step whether every step is a multiple of it."""

    def __init__(self, spec: ChannelSpec):
        self.spec = spec
        self.low, self.high, self.quantum = math.inf, -math.inf, math.inf
        self.on_grid = dict.fromkeys(_DEGREE_STEPS, True)
        self.last: float | None = None

    def add(self, angle: np.ndarray) -> None:
        self.low, self.high = min(self.low, float(angle.min())), max(self.high, float(angle.max()))
        joined = angle if self.last is None else np.concatenate(([self.last], angle))
        steps = np.abs(np.diff(joined))
        steps = steps[steps > 0]
        if steps.size:
            self.quantum = min(self.quantum, float(steps.min()))
        for q, ok in self.on_grid.items():
            self.on_grid[q] = ok and bool(np.allclose(steps / q, np.round(steps / q)))
        self.last = float(angle[-1])

    def warn(self, path: Path) -> None:
        spec, span = self.spec, self.high - self.low
        quantum = self.quantum if math.isfinite(self.quantum) else 0.0
        on_degree_grid = any(
            math.isclose(quantum, q, rel_tol=1e-6) and self.on_grid[q] for q in _DEGREE_STEPS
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
                stacklevel=4,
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


def _open(path: Path, skip_rows: int, specs: list[ChannelSpec]):
    if path.suffix.lower() in _MAT_SUFFIXES:
        return MatSource(path)
    return TextSource(path, skip_rows, [s.source for s in specs])


def _check_lengths(values: dict[str, np.ndarray], specs: list[ChannelSpec], source) -> None:
    first = specs[0]
    for s in specs[1:]:
        if values[s.role].size != values[first.role].size:
            raise InputError(
                f"{s.role} ({source.describe(s.source)}) has {values[s.role].size} samples, "
                f"{first.role} ({source.describe(first.source)}) has {values[first.role].size}",
                path=source.path,
            )


def _utf8(name: str) -> str:
    """A file name's bytes that are not UTF-8 (a Latin-1 name: lone surrogates in Python) as
    U+FFFD: a recording's names and metadata are UTF-8 text."""
    return name.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
