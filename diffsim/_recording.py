"""Recordings: logged trials with their channels, units and metadata.

These are plain, immutable numpy containers (the file formats live in `_mcap.py` and
`_importers.py`); `diffsim.trial_inputs` turns one into the arrays `simulate` consumes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

KINDS = ("chirp", "free_swing", "step", "sine", "walking", "closed_loop", "open_loop")
JOINTS = ("rotary", "prismatic")


def check_spacing(time: np.ndarray, where: str, *, path=None) -> None:
    """`InputError` if the median spacing of a strictly increasing time axis [s] is not a
    sample rate diffsim can compute with (`MIN_SAMPLE_RATE` to `MAX_SAMPLE_RATE`): a denormal
    spacing (1e-320 s), a unit typo, a time column of 1e300 s steps."""
    check_period(float(np.median(np.diff(time))), where, path=path)


def check_period(spacing: float, where: str, *, path=None) -> None:
    """`check_spacing` of a median spacing [s] already known (of a channel read in blocks)."""
    from ._errors import InputError
    from ._units import MAX_SAMPLE_RATE, MIN_SAMPLE_RATE

    with np.errstate(divide="ignore", over="ignore"):
        rate = float(np.float64(1.0) / np.float64(spacing))
    if not MIN_SAMPLE_RATE <= rate <= MAX_SAMPLE_RATE:
        raise InputError(
            f"{where}: the median time step {spacing:g} s is a sample rate of {rate:g} Hz, "
            f"outside {MIN_SAMPLE_RATE:g} to {MAX_SAMPLE_RATE:g} Hz (time in another unit?)",
            path=path,
        )


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)  # a copy: the caller's array stays theirs
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Channel:
    """One signal, sampled at the trial's `time`, in SI units."""

    values: np.ndarray  # float64 [time]
    unit: str

    def __post_init__(self):
        object.__setattr__(self, "values", _frozen(self.values))

    def __eq__(self, other):
        return (
            isinstance(other, Channel)
            and self.unit == other.unit
            and self.values.shape == other.values.shape
            and np.array_equal(self.values.view(np.uint64), other.values.view(np.uint64))
        )


@dataclasses.dataclass(frozen=True, eq=False)
class Trial:
    """One logged trial.

    Attributes:
        name: unique within a recording.
        kind: one of `KINDS`.
        joint: "rotary" (rad, N m) or "prismatic" (m, N).
        time: sample times [s], strictly increasing, shape [time].
        channels: role -> Channel (roles of `diffsim._units.ROLES`, optionally prefixed by a
            joint name, "knee.position").
        metadata: free JSON-able facts: the controller and its gains, the source file, ...
    """

    name: str
    kind: str
    joint: str
    time: np.ndarray
    channels: Mapping[str, Channel]
    metadata: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "time", _frozen(self.time))
        object.__setattr__(self, "channels", MappingProxyType(dict(self.channels)))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    @property
    def sample_period(self) -> float:
        """Median spacing of `time` [s]."""
        return float(np.median(np.diff(self.time)))

    @property
    def sample_rate(self) -> float:
        return 1.0 / self.sample_period

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    def __getitem__(self, role: str) -> np.ndarray:
        return self.channels[role].values

    def __eq__(self, other):
        return (
            isinstance(other, Trial)
            and (self.name, self.kind, self.joint) == (other.name, other.kind, other.joint)
            and Channel(self.time, "s") == Channel(other.time, "s")
            and dict(self.channels) == dict(other.channels)
            and dict(self.metadata) == dict(other.metadata)
        )


@dataclasses.dataclass(frozen=True, eq=True)
class Recording:
    """One session: one or more trials."""

    trials: tuple[Trial, ...]
    metadata: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "trials", tuple(self.trials))
        names = [t.name for t in self.trials]
        if len(set(names)) != len(names):
            raise ValueError(f"trial names must be unique, got {names}")

    def trial(self, name: str) -> Trial:
        for t in self.trials:
            if t.name == name:
                return t
        raise KeyError(name)
