"""Recordings as MCAP files: JSON messages with a JSON Schema, units and metadata in records.

Layout (the self-describing convention Foxglove reads and plots):

- one topic per trial, `/trials/<name>`, message encoding "json", with a "jsonschema" schema
  whose properties are `t` and the trial's channel roles, each described with its unit;
- one message per sample, `{"t": seconds, "<role>": value, ...}`, log_time = round(t * 1e9) ns,
  shifted so the earliest sample of the file is at 0 when a trial starts before t = 0;
- a metadata record `diffsim.recording` (format version, recording metadata, trial names) and
  one `diffsim.trial.<name>` per trial (kind, joint, samples, units, channel order, metadata).
  Metadata values must be strings, so each is JSON.

Python's `json` writes floats by `repr`, which reads back to the same double, so a recording
written and read back is equal to the bit. Reading validates every CRC (chunks, the data
section and the summary): a corrupt file is an `InputError`, never a silently wrong signal.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel as McapChannel
from mcap.records import Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from ._errors import InputError, found
from ._files import atomic_open, parse_json
from ._mcap_framing import check_file, records, why
from ._mcap_samples import Running, Samples, properties
from ._recording import JOINTS, KINDS, Channel, Recording, Trial, check_spacing

FORMAT = "diffsim.recording"
VERSION = 1
PROFILE = "diffsim"
_TRIAL_PREFIX = "diffsim.trial."
_TOPIC_PREFIX = "/trials/"
_CHUNK_SIZE = 4 * 1024 * 1024  # a few chunks per long trial: fewer CRC/compression calls
_ROWS = 65536  # samples written per block: memory does not grow with the trial


def _compression() -> CompressionType:
    """zstd when the `zstandard` module is present, else lz4, else none (mcap's own fallback
    would raise)."""
    for kind, module in ((CompressionType.ZSTD, "zstandard"), (CompressionType.LZ4, "lz4")):
        try:
            __import__(module)
            return kind
        except ImportError:
            continue
    return CompressionType.NONE


# -- writing ------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TrialBlocks:
    """A trial as `write_recording` writes it: its samples in blocks, so that a long import
    never holds them whole. Its values must be finite (the importer checks each).

    Attributes:
        name, kind, joint, metadata: as `Trial`'s.
        units: role -> unit, in the channels' order.
        samples: the number of samples.
        period: the median spacing of the times [s] (the document's sample rate).
        first, last: the first and last times [s].
        blocks: starts a pass over the samples: (time [s], *channels in `units` order) arrays
            [rows] a block at a time.
    """

    name: str
    kind: str
    joint: str
    units: Mapping[str, str]
    metadata: Mapping[str, Any]
    samples: int
    period: float
    first: float
    last: float
    blocks: Callable[[], Iterable[Sequence[np.ndarray]]]


def write_recording(path: str | os.PathLike, recording: Recording, *, force: bool = False) -> None:
    """Write `recording` to an MCAP file at `path`, atomically.

    Args:
        path: the output file; an existing one is replaced only when `force`.
        recording: its values must be finite and its metadata JSON that reads back equal
            (strings as keys; lists, not tuples), else `ValueError`, before anything is written.
        force: replace an existing `path`.
    """
    for trial in recording.trials:
        _check_values(trial)
    write_trials(path, [_blocks(t) for t in recording.trials], recording.metadata, force=force)


def write_trials(
    path: str | os.PathLike,
    trials: Sequence[TrialBlocks],
    metadata: Mapping[str, Any],
    *,
    force: bool = False,
) -> None:
    """`write_recording` of trials given in blocks, with the recording's `metadata`."""
    documents = [_trial_document(trial) for trial in trials]
    recording_meta = _json(metadata, "recording metadata")
    offset = min((min(0.0, t.first) for t in trials), default=0.0)
    last = max((t.last for t in trials), default=0.0)
    if (last - offset) * 1e9 >= 2**63:  # log times are uint64 ns: epoch times in ms, say
        offset = min(t.first for t in trials)
    with atomic_open(path, "wb", force=force) as f:
        writer = Writer(
            f, chunk_size=_CHUNK_SIZE, compression=_compression(), enable_data_crcs=True
        )
        writer.start(profile=PROFILE, library=f"diffsim/{VERSION}")
        for trial, document in zip(trials, documents, strict=True):
            _write_trial(writer, trial, document, offset)
        writer.add_metadata(
            FORMAT,
            {
                "version": str(VERSION),
                "metadata": recording_meta,
                "trials": json.dumps([t.name for t in trials]),
            },
        )
        writer.finish()


def _check_values(trial: Trial) -> None:
    for role, channel in [("t", Channel(trial.time, "s")), *trial.channels.items()]:
        bad = np.flatnonzero(~np.isfinite(channel.values))
        if bad.size:
            raise ValueError(
                f"trial {trial.name!r}, channel {role!r}, sample {bad[0]}: "
                f"{channel.values[bad[0]]} is not finite (JSON has no NaN or inf)"
            )
        if channel.values.shape != trial.time.shape:
            raise ValueError(
                f"trial {trial.name!r}, channel {role!r}: {channel.values.shape[0]} samples, "
                f"time has {trial.time.shape[0]}"
            )


def _blocks(trial: Trial) -> TrialBlocks:
    arrays = [trial.time, *(c.values for c in trial.channels.values())]
    n = trial.time.size
    return TrialBlocks(
        name=trial.name,
        kind=trial.kind,
        joint=trial.joint,
        units={role: c.unit for role, c in trial.channels.items()},
        metadata=trial.metadata,
        samples=n,
        period=trial.sample_period if n > 1 else math.nan,
        first=float(trial.time[0]) if n else 0.0,
        last=float(trial.time[-1]) if n else 0.0,
        blocks=lambda: ([a[k : k + _ROWS] for a in arrays] for k in range(0, n, _ROWS)),
    )


def _trial_document(trial: TrialBlocks) -> dict[str, str]:
    """The `diffsim.trial.<name>` metadata record (every value a string, as MCAP requires)."""
    return {
        "name": trial.name,
        "kind": trial.kind,
        "joint": trial.joint,
        "topic": _TOPIC_PREFIX + trial.name,
        "samples": str(trial.samples),
        "sample_rate": json.dumps(1.0 / trial.period if trial.samples > 1 else None),
        "channels": json.dumps(list(trial.units)),
        "units": json.dumps(dict(trial.units)),
        "metadata": _json(trial.metadata, f"trial {trial.name!r} metadata"),
    }


def _json(metadata: Mapping[str, Any], what: str) -> str:
    """JSON of `metadata`, refusing what would not read back equal (tuples, int keys, NaN)."""
    try:
        text = json.dumps(dict(metadata), allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what} is not JSON: {e}") from None
    if json.loads(text) != dict(metadata):
        raise ValueError(f"{what} would not read back equal from JSON (tuples? non-str keys?)")
    return text


def _schema(trial: TrialBlocks) -> bytes:
    properties = {"t": {"type": "number", "description": "time [s]"}}
    for role, unit in trial.units.items():
        properties[role] = {"type": "number", "description": f"{role} [{unit}]"}
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"diffsim sample of trial {trial.name}",
        "type": "object",
        "properties": properties,
        "required": list(properties),
    }
    return json.dumps(schema).encode()


def _write_trial(
    writer: Writer, trial: TrialBlocks, document: dict[str, str], offset: float
) -> None:
    schema_id = writer.register_schema(
        name=f"{_TRIAL_PREFIX}{trial.name}", encoding="jsonschema", data=_schema(trial)
    )
    channel_id = writer.register_channel(
        topic=document["topic"], message_encoding="json", schema_id=schema_id
    )
    keys = ["t", *trial.units]
    # `%r` of a Python float is what json writes (its repr), which reads back to the same bits;
    # keys as json escapes them ("%" doubled for the template).
    template = "{" + ",".join(json.dumps(k).replace("%", "%%") + ":%r" for k in keys) + "}"
    start = 0
    for block in trial.blocks():  # Python floats for one block at a time
        columns = [np.asarray(a).tolist() for a in block]
        for sequence, row in enumerate(zip(*columns, strict=True), start=start):
            ns = round((row[0] - offset) * 1e9)
            writer.add_message(
                channel_id=channel_id,
                log_time=ns,
                publish_time=ns,
                sequence=sequence,
                data=(template % row).encode(),
            )
        start += len(columns[0])
    writer.add_metadata(_TRIAL_PREFIX + trial.name, document)


# -- reading ------------------------------------------------------------------------------------


def read_recording(path: str | os.PathLike) -> Recording:
    """Read a recording written by `write_recording`.

    Raises:
        InputError: naming the file and what is wrong, if it cannot be read, is not MCAP, is
            corrupt or truncated (CRC checks), or is MCAP but not a diffsim recording.
    """
    return Recording(*_read(Path(path), Samples, _built_trial))


def summarise_recording(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Per trial of a recording: name, kind, joint, duration [s], rate [Hz], samples, gaps
    (time [s] and length [s] of each), jitter (a fraction), channels (role -> unit, min, max)
    and metadata; every check of `read_recording` made, in memory that does not grow with the
    samples (messages are summarised as they come; the times wait in a temporary file for the
    clock's checks). Raises as `read_recording`."""
    return _read(Path(path), Running, _summary)[0]


def _read(path: Path, rows: type[Samples], build) -> tuple[list, dict]:
    try:
        f = open(path, "rb")  # noqa: SIM115 (closed below; read as a stream, never whole)
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", path=path) from None
    with f:
        size = os.fstat(f.fileno()).st_size
        check_file(f, size, path)
        return _recording(records(f, size, path), path, rows, build)


MAX_MESSAGES = 10**8  # samples of all trials together, as `diffsim simulate` makes at most


def _recording(records: Iterable, path: Path, rows: type[Samples], build) -> tuple[list, dict]:
    """(the trials, each made by `build` from its channel's `rows`, the recording's metadata)."""
    messages: dict[int, Samples] = {}
    try:
        return _trials(records, path, rows, build, messages)
    finally:  # the temporary files of a summary
        for channel_rows in messages.values():
            channel_rows.close()


def _trials(records: Iterable, path: Path, rows, build, messages: dict) -> tuple[list, dict]:
    metadata: dict[str, dict[str, str]] = {}
    schemas: dict[int, Schema] = {}
    channels: dict[int, McapChannel] = {}
    count = 0
    for r in records:
        if isinstance(r, Metadata):
            metadata[r.name] = r.metadata
        elif isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, McapChannel):
            channels[r.id] = r
        elif isinstance(r, Message):
            if r.channel_id not in messages:
                messages[r.channel_id] = rows(properties(r.channel_id, channels, schemas))
            messages[r.channel_id].add(r.data)
            count += 1
            if count > MAX_MESSAGES:
                raise InputError(
                    f"more than {MAX_MESSAGES:.0e} messages: more samples than diffsim reads",
                    path=path,
                )
    head = metadata.get(FORMAT)
    if head is None:
        raise InputError(
            f"an MCAP file, but not a diffsim recording (no {FORMAT!r} metadata)",
            path=path,
        )
    try:
        version = int(head["version"])
        names = parse_json(head["trials"])
        recording_meta = parse_json(head["metadata"])
    except (KeyError, ValueError) as e:
        raise InputError(f"malformed {FORMAT!r} metadata: {why(e)}", path=path) from None
    if version > VERSION:
        raise InputError(f"format version {version}; this diffsim reads up to {VERSION}", path=path)
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise InputError(
            f"no trials (the {FORMAT!r} metadata lists {found(names)}, not names)",
            path=path,
        )
    if not isinstance(recording_meta, dict):
        raise InputError(f"malformed {FORMAT!r} metadata: 'metadata' is not an object", path=path)
    by_topic: dict[str, McapChannel] = {}
    for c in channels.values():
        if c.topic in by_topic:  # which would a trial on it read? Neither, silently.
            raise InputError(
                f"channels {by_topic[c.topic].id} and {c.id} share the topic {c.topic!r}",
                path=path,
            )
        by_topic[c.topic] = c
    topics: dict[str, str] = {}
    trials = []
    for name in names:
        if names.count(name) > 1:
            raise InputError(f"trial {name!r} is listed more than once", path=path)
        document = metadata.get(_TRIAL_PREFIX + str(name))
        if document is None:
            raise InputError(f"trial {name!r}: no {_TRIAL_PREFIX}{name} metadata", path=path)
        topic = document.get("topic")
        if topic in topics:
            raise InputError(
                f"trials {topics[topic]!r} and {name!r} name the same topic {topic!r}", path=path
            )
        topics[topic] = name
        trials.append(_trial(document, by_topic, schemas, messages, path, build))
    return trials, recording_meta


def _trial(document, by_topic, schemas, messages, path: Path, build):
    name = document.get("name", "?")
    where = f"trial {name!r}"
    try:
        roles = parse_json(document["channels"])
        units = parse_json(document["units"])
        samples = int(document["samples"])
        trial_meta = parse_json(document["metadata"])
        topic, kind, joint = document["topic"], document["kind"], document["joint"]
    except (KeyError, ValueError) as e:
        raise InputError(f"{where}: malformed metadata: {why(e)}", path=path) from None
    for field, value, ok in (
        ("channels", roles, isinstance(roles, list) and all(isinstance(r, str) for r in roles)),
        (
            "units",
            units,
            isinstance(units, dict) and all(isinstance(u, str) for u in units.values()),
        ),
        ("metadata", trial_meta, isinstance(trial_meta, dict)),
    ):
        if not ok:
            kind_of = {"channels": "a list of names", "units": "an object of unit names"}
            raise InputError(
                f"{where}: malformed metadata: {field!r} is {found(value)}, not "
                f"{kind_of.get(field, 'an object')}",
                path=path,
            )
    if len(set(roles)) != len(roles):
        raise InputError(f"{where}: malformed metadata: a channel is listed twice", path=path)
    channel = by_topic.get(topic)
    if channel is None:
        raise InputError(f"{where}: no channel on topic {topic!r}", path=path)
    _check_schema(schemas.get(channel.schema_id), channel, ["t", *roles], where, path)
    for what, value, known in (("kind", kind, KINDS), ("joint", joint, JOINTS)):
        if value not in known:
            raise InputError(
                f"{where}: unknown {what} {value!r} (known: {', '.join(known)})", path=path
            )
    rows = messages.get(channel.id, Samples([]))
    if rows.count != samples:
        raise InputError(f"{where}: {rows.count} messages, metadata says {samples}", path=path)
    if samples < 2:
        raise InputError(f"{where}: {samples} sample(s); a trial needs 2", path=path)
    missing = [r for r in roles if not isinstance(units, dict) or r not in units]
    if missing:
        raise InputError(f"{where}, channel {missing[0]!r}: no unit in the metadata", path=path)
    return build(rows, name, kind, joint, roles, units, trial_meta, where, path)


def _built_trial(rows: Samples, name, kind, joint, roles, units, trial_meta, where, path):
    columns = rows.columns(["t", *roles], where, path)
    _check_time(columns[0], where, path)
    return Trial(
        name=name,
        kind=kind,
        joint=joint,
        time=columns[0],
        channels={r: Channel(c, units[r]) for r, c in zip(roles, columns[1:], strict=True)},
        metadata=trial_meta,
    )


def _summary(rows: Running, name, kind, joint, roles, units, trial_meta, where, path) -> dict:
    ranges, clock = rows.summary(["t", *roles], where, path)
    return {
        "name": name,
        "kind": kind,
        "joint": joint,
        "duration": float(rows.last - rows.first),
        "rate": 1.0 / clock.period,
        "samples": rows.count,
        "gaps": [
            {"time": float(t), "length": float(g)}
            for t, g in zip(clock.gap_times, clock.gap_lengths, strict=True)
        ],
        "jitter": clock.jitter,
        "channels": {
            r: {"unit": units[r], "min": ranges[r][0], "max": ranges[r][1]} for r in roles
        },
        "metadata": dict(trial_meta),
    }


def _check_schema(schema, channel, keys: list[str], where: str, path: Path) -> None:
    if schema is None or schema.encoding != "jsonschema" or channel.message_encoding != "json":
        raise InputError(f"{where}: expected JSON messages with a jsonschema schema", path=path)
    try:
        properties = json.loads(schema.data)["properties"]
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{where}: schema is not a JSON Schema object", path=path) from None
    if sorted(properties) != sorted(keys):
        raise InputError(
            f"{where}: schema has properties {sorted(properties)}, expected {sorted(keys)}",
            path=path,
        )


def _check_time(time: np.ndarray, where: str, path: Path) -> None:
    bad = np.flatnonzero(~(np.diff(time) > 0))
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(
            f"{where}, sample {k}: time {float(time[k])!r} s does not strictly increase "
            f"(previous sample: {float(time[k - 1])!r} s)",
            path=path,
        )
    check_spacing(time, where, path=path)
