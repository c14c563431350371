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
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import InputError
from ._recording import JOINTS, KINDS, Channel, Recording, Trial
from ._units import MAX_SAMPLE_RATE, role_unit, to_si
from .importers.clock import GAP_FACTOR, GapWarning, JitterWarning, checked_time, warn_of_clock  # noqa: F401
from .importers.mat import MatSource
from .importers.ros2 import Ros2Source, is_bag
from .importers.sources import ChannelSpec, parse_channel, parse_source  # noqa: F401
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
    path = Path(src)
    bag = is_bag(path)
    specs = _check_arguments(kind, joint, rate, skip_rows, channels, bag=bag)
    source = Ros2Source(path, specs) if bag else _open(path, skip_rows, specs)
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


def _utf8(name: str) -> str:
    """A file name's bytes that are not UTF-8 (a Latin-1 name: lone surrogates in Python) as
    U+FFFD: a recording's names and metadata are UTF-8 text."""
    return name.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
