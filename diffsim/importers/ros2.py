"""ROS 2 bags (MCAP with ros2msg schemas, CDR messages) as a source of channels.

A channel's SOURCE is `TOPIC.FIELD[KEY]` (`diffsim.importers.sources`): `/joint_states.
position[knee]` is the `position` array of a sensor_msgs/msg/JointState at the entry whose
`name` is "knee" (`[2]`: entry 2), `/motor/current.data` the number of a std_msgs/msg/Float64.
Messages are decoded by `mcap-ros2-support` from the schemas the bag carries. A message's time
is its `header.stamp` where it has a header, else the recorder's log time (or the log time
when the spec asks: `time=TOPIC.log_time`); the trial starts at 0 at the first message.
The first channel's topic sets the samples; a channel of another topic is interpolated
(linearly) onto its times, which is said in the trial metadata and in a warning.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .sources import ChannelSpec, Source, parse_source

ROS2_ENCODING = "ros2msg"
_LOG_TIME = "log_time"


class ResampledWarning(UserWarning):
    """A channel of one topic was interpolated onto the times of another."""


def _reader(stream, path: Path):
    """mcap's reader, once every chunk is known to inflate to its declared size (mcap's own
    decompression trusts the compressed frame: a bomb would take the memory)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from .._mcap_chunks import check_chunks

    try:
        check_chunks(stream)
        return make_reader(stream, decoder_factories=[DecoderFactory()])
    except Exception as e:  # noqa: BLE001 (the mcap library raises many types, all meaning one thing)
        raise InputError(f"not a readable MCAP file: {e}", path=path) from None


def topics(path: Path) -> dict[str, dict[str, Any]]:
    """topic -> {"type", "encoding", "log_times" [ns, int64]} of every channel with messages."""
    out: dict[str, dict[str, Any]] = {}
    try:
        with open(path, "rb") as f:
            for schema, channel, message in _reader(f, path).iter_messages(log_time_order=False):
                entry = out.setdefault(
                    channel.topic,
                    {
                        "type": schema.name if schema else "",
                        "encoding": schema.encoding if schema else "",
                        "log_times": [],
                    },
                )
                entry["log_times"].append(message.log_time)
    except InputError:
        raise
    except Exception as e:  # noqa: BLE001
        raise InputError(
            f"not a readable MCAP file (corrupt or truncated?): {e}", path=path
        ) from None
    for entry in out.values():
        entry["log_times"] = np.sort(np.asarray(entry["log_times"], dtype=np.int64))
    return out


def is_ros2(path: Path) -> bool:
    """Whether an MCAP file is a ROS 2 recording: a channel of CDR messages with a ros2msg
    schema (a diffsim recording has JSON messages), read from its summary when it has one,
    else from its first message; False for anything unreadable (the diffsim reader then says
    what is wrong)."""
    from mcap.reader import make_reader

    from .._mcap_chunks import check_chunks

    def ros2(schema, channel) -> bool:
        return (
            schema is not None
            and schema.encoding == ROS2_ENCODING
            and channel.message_encoding == "cdr"
        )

    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is not None and summary.channels:
                return any(
                    ros2(summary.schemas.get(c.schema_id), c) for c in summary.channels.values()
                )
            check_chunks(f)  # before mcap's own decompression of the first chunk
            for schema, channel, _ in make_reader(f).iter_messages(log_time_order=False):
                return ros2(schema, channel)
    except Exception:  # noqa: BLE001 (not readable as MCAP)
        return False
    return False


def is_bag(path: Path) -> bool:
    """Whether a log to import is a ROS 2 bag; `InputError` for no file, or an MCAP file that
    is not one."""
    if path.is_dir():
        raise InputError("is a directory, not a log file", path=path)
    if not path.is_file():
        raise InputError("no such file", path=path)
    if path.suffix.lower() != ".mcap":
        return False
    if not is_ros2(path):
        raise InputError(
            "an MCAP file without ROS 2 (ros2msg) schemas: a diffsim recording already? "
            "It needs no import (diffsim inspect shows what it holds)",
            path=path,
        )
    return True


def _decoded(path: Path, wanted: set[str]) -> dict[str, list[tuple[int, Any]]]:
    """topic -> [(log time ns, decoded message)] in log-time order, for the `wanted` topics."""
    out: dict[str, list[tuple[int, Any]]] = {t: [] for t in wanted}
    try:
        with open(path, "rb") as f:
            for _, channel, message, decoded in _reader(f, path).iter_decoded_messages(
                topics=sorted(wanted)
            ):
                out[channel.topic].append((message.log_time, decoded))
    except Exception as e:  # noqa: BLE001
        raise InputError(f"cannot decode the ROS 2 messages: {e}", path=path) from None
    return out


def fields_of(message) -> list[str]:
    return list(getattr(type(message), "__slots__", ()))


def joint_names(message) -> list[str] | None:
    """The `name` entries of a JointState-like message; None if it has none."""
    names = getattr(message, "name", None)
    if isinstance(names, (list, tuple)) and all(isinstance(n, str) for n in names):
        return list(names)
    return None


class Ros2Source:
    """The channels of a ROS 2 bag, decoded and put on the first channel's topic's times."""

    def __init__(self, path: Path, specs: Sequence[ChannelSpec]):
        self.path = path
        self.listing = topics(path)
        where = {s.role: parse_source(s.source) for s in specs}
        for w in where.values():
            self._check_topic(w)
        data = [s for s in specs if s.role != "time"]
        self.base = where[data[0].role].name
        time_spec = next((s for s in specs if s.role == "time"), None)
        wanted = {w.name for w in where.values()}
        messages = _decoded(path, wanted)
        if time_spec is not None:
            self._check_time_spec(where["time"])
            self.base = where["time"].name
        self.clock = _LOG_TIME if time_spec is not None else "header.stamp"
        stamps = {t: self._stamps(t, messages[t], force_log=time_spec is not None) for t in wanted}
        start = stamps[self.base][0]
        times = {t: (ns - start) * 1e-9 for t, ns in stamps.items()}
        self.time_values = times[self.base]
        self.resampled: dict[str, str] = {}
        self.values: dict[str, np.ndarray] = {}
        for s in data:
            w = where[s.role]
            raw = np.array([_number(m, w, k, self) for k, (_, m) in enumerate(messages[w.name])])
            if w.name != self.base:
                raw = self._onto_base(raw, times[w.name], s)
            self.values[s.source] = raw
        if time_spec is not None:
            self.values[time_spec.source] = self.time_values

    def _check_topic(self, w: Source) -> None:
        if w.name not in self.listing:
            have = ", ".join(f"{t} ({e['type']})" for t, e in sorted(self.listing.items()))
            raise InputError(f"no topic {w.name!r} (topics: {have or 'none'})", path=self.path)

    def _check_time_spec(self, w: Source) -> None:
        if w.fields != (_LOG_TIME,) or w.key is not None:
            raise InputError(
                f"time={w.text}: a bag's time is header.stamp (else the log time) of the "
                f"first channel's topic; to use the log time, map time={w.name}.{_LOG_TIME}",
                path=self.path,
            )

    def _stamps(self, topic: str, messages: list, *, force_log: bool) -> np.ndarray:
        """Times [ns, int64] of a topic's messages: header.stamp where present, else log."""
        log = np.array([ns for ns, _ in messages], dtype=np.int64)
        header = getattr(messages[0][1], "header", None)
        if force_log or header is None or not hasattr(header, "stamp"):
            return log
        stamp = np.array(
            [int(m.header.stamp.sec) * 10**9 + int(m.header.stamp.nanosec) for _, m in messages],
            dtype=np.int64,
        )
        if not np.any(stamp):
            raise InputError(
                f"topic {topic!r}: header.stamp is 0 in all {stamp.size} messages (stamps never "
                f"set?); its log times span {(log[-1] - log[0]) * 1e-9:.6g} s: to use them, map "
                f"time={topic}.{_LOG_TIME}",
                path=self.path,
            )
        return stamp

    def _onto_base(self, raw: np.ndarray, own: np.ndarray, spec: ChannelSpec) -> np.ndarray:
        base = self.time_values
        inside = (base >= own[0]) & (base <= own[-1])
        if not inside.all():
            first, last = np.flatnonzero(inside)[[0, -1]] if inside.any() else (0, -1)
            raise InputError(
                f"{spec.text}: topic {parse_source(spec.source).name!r} spans "
                f"{own[0]:.6g} to {own[-1]:.6g} s, {self.base!r} {base[0]:.6g} to {base[-1]:.6g} s "
                f"(from its first message): the channels share only samples {first} to {last}",
                path=self.path,
            )
        note = f"interpolated linearly onto the times of {self.base}"
        self.resampled[spec.role] = note
        warnings.warn(
            f"{self.path}: {spec.text}: {parse_source(spec.source).name} ({own.size} messages) "
            f"{note} ({base.size} messages)",
            ResampledWarning,
            stacklevel=4,
        )
        return np.interp(base, own, raw)

    # -- the reader interface of diffsim._importers ------------------------------------------

    def describe(self, source: str) -> str:
        return f"{source!r}"

    def locate(self, k: int) -> str:
        return f"message {k} of {self.base}"

    def column(self, source: str) -> np.ndarray:
        return self.values[source]

    def time(self) -> np.ndarray:
        return self.time_values

    def scale(self, text: str, role: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"{role}: scale {text!r} is not a number", path=self.path) from None
        if not np.isfinite(value):
            raise InputError(f"{role}: scale {text!r} is not finite", path=self.path)
        return value

    def extra_metadata(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "time": f"{self.clock} of {self.base}",
            "topics": {t: e["type"] for t, e in sorted(self.listing.items())},
        }
        if self.resampled:
            out["resampled"] = dict(self.resampled)
        return out


def _number(message, w: Source, k: int, source: Ros2Source) -> float:
    """The number at `w.fields[w.key]` in message k of topic `w.name`."""
    value = message
    for depth, field in enumerate(w.fields):
        if not hasattr(value, field) or field not in fields_of(value):
            parent = ".".join((w.name, *w.fields[:depth]))
            have = ", ".join(fields_of(value)) or f"a {type(value).__name__}"
            raise InputError(
                f"{w.text!r}: {parent} has no field {field!r} (fields: {have})", path=source.path
            )
        value = getattr(value, field)
    if w.key is not None:
        value = _entry(message, value, w, k, source)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        what = f"an array of {len(value)}" if hasattr(value, "__len__") else type(value).__name__
        hint = "; add [KEY] (an index, or a joint name)" if hasattr(value, "__len__") else ""
        raise InputError(
            f"{w.text!r}, message {k}: {'.'.join((w.name, *w.fields))} is {what}, not a "
            f"number{hint}",
            path=source.path,
        )
    return float(value)


def _entry(message, array, w: Source, k: int, source: Ros2Source):
    """Entry `w.key` of `array`: by index, or by joint name through the message's `name`."""
    field = ".".join((w.name, *w.fields))
    if not hasattr(array, "__len__"):
        raise InputError(f"{w.text!r}: {field} is a number, not an array", path=source.path)
    if isinstance(w.key, int):
        index = w.key
    else:
        names = joint_names(message)
        if names is None:
            raise InputError(
                f"{w.text!r}: {w.name} has no `name` list to look up {w.key!r} in: give an index",
                path=source.path,
            )
        if w.key not in names:
            raise InputError(
                f"{w.text!r}, message {k}: no joint {w.key!r} in {w.name}.name "
                f"(names: {', '.join(names) or 'none'})",
                path=source.path,
            )
        index = names.index(w.key)
    if not 0 <= index < len(array):
        raise InputError(
            f"{w.text!r}, message {k}: {field} has {len(array)} entries; [{index}] is out of range",
            path=source.path,
        )
    return array[index]


def bag_summary(path: Path) -> list[dict[str, Any]]:
    """Per topic: name, type, messages, rate [Hz] (median log-time spacing), the fields of
    its first message (numbers and number arrays, dotted into nested messages), and the joint
    names of a JointState-like message (one with a `name` list)."""
    listing = topics(path)
    first = {t: m[0][1] for t, m in _first_messages(path, set(listing)).items() if m}
    out = []
    for topic, entry in sorted(listing.items()):
        log = entry["log_times"]
        spacing = np.diff(log) * 1e-9
        row: dict[str, Any] = {
            "topic": topic,
            "type": entry["type"],
            "messages": int(log.size),
            "rate": float(1 / np.median(spacing))
            if spacing.size and np.median(spacing) > 0
            else None,
        }
        message = first.get(topic)
        if message is not None:
            row["fields"] = _numeric_fields(message)
            names = joint_names(message)
            if names is not None:
                row["joints"] = names
            row["stamped"] = hasattr(getattr(message, "header", None), "stamp")
        out.append(row)
    return out


def _first_messages(path: Path, wanted: set[str]) -> dict[str, list]:
    out: dict[str, list] = {}
    try:
        with open(path, "rb") as f:
            for _, channel, message, decoded in _reader(f, path).iter_decoded_messages(
                log_time_order=False
            ):
                if channel.topic not in out:
                    out[channel.topic] = [(message.log_time, decoded)]
                if len(out) == len(wanted):
                    break
    except Exception as e:  # noqa: BLE001
        raise InputError(f"cannot decode the ROS 2 messages: {e}", path=path) from None
    return out


def _numeric_fields(message, prefix: str = "") -> list[str]:
    """`a.b` for a number, `a.b[]` for an array of numbers, skipping header stamps."""
    out = []
    for field in fields_of(message):
        value = getattr(message, field)
        name = prefix + field
        if field == "header":
            continue
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out.append(name)
        elif (
            isinstance(value, (list, tuple, np.ndarray))
            and len(value)
            and all(
                isinstance(v, (int, float, np.number)) and not isinstance(v, bool) for v in value
            )
        ):
            out.append(name + "[]")
        elif fields_of(value):
            out.extend(_numeric_fields(value, name + "."))
    return out
