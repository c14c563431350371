"""MCAP recordings: bit-exact round trips, the Foxglove layout, and corrupt files refused."""

import json
import os
import tempfile
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from mcap.reader import make_reader
from mcap.writer import Writer

from diffsim._errors import InputError
from diffsim._mcap import read_recording, write_recording
from diffsim._recording import Channel, Recording, Trial

# Floats whose text form is easy to get wrong: signed zero, subnormals, the extremes, values
# that need all 17 significant digits.
AWKWARD = np.array(
    [
        -0.0,
        5e-324,
        -2.2250738585072014e-308,
        1.7976931348623157e308,
        0.1,
        1 / 3,
        np.pi,
        np.nextafter(1.0, 2.0),
        -123456789.123456789,
        1e-300,
    ]
)


def _trial(name="a", n=10, start=0.0, seed=0, **metadata):
    rng = np.random.default_rng(seed)
    return Trial(
        name,
        "chirp",
        "rotary",
        start + np.cumsum(rng.uniform(1e-4, 2e-3, n)),
        {"position": Channel(rng.normal(size=n), "rad"), "torque": Channel(AWKWARD[:n], "N m")},
        metadata,
    )


def _round_trip(recording, directory):
    path = os.path.join(directory, "r.mcap")
    write_recording(path, recording)
    return read_recording(path)


def test_round_trip_is_bit_exact(tmp_path):
    recording = Recording(
        (_trial(controller={"type": "pd", "kp": 0.1, "gains": [1.0, 2.5e-7]}, source="é.csv"),),
        {"operator": "bench 2", "notes": None},
    )
    back = _round_trip(recording, tmp_path)
    assert back == recording
    torque = back.trials[0]["torque"]
    assert np.array_equal(torque.view(np.uint64), AWKWARD.view(np.uint64))
    assert np.signbit(torque[0])  # -0.0 stays negative
    # The equality above is sensitive to the last bit:
    nudged = dict(recording.trials[0].channels)
    one_ulp = AWKWARD.copy()
    one_ulp[4] = np.nextafter(one_ulp[4], 1.0)
    nudged["torque"] = Channel(one_ulp, "N m")
    t = recording.trials[0]
    assert Trial(t.name, t.kind, t.joint, t.time, nudged, t.metadata) != back.trials[0]


finite = st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=True, width=64)


@settings(max_examples=40, deadline=None)
@given(
    values=arrays(np.float64, st.integers(2, 40), elements=finite),
    start=st.floats(-1e3, 1e3),
)
def test_round_trip_of_any_finite_floats(values, start):
    n = values.size
    time_ = start + np.arange(n) * 1e-3
    trial = Trial("h", "step", "prismatic", time_, {"position": Channel(values, "m")}, {"x": 1.5})
    with tempfile.TemporaryDirectory() as d:
        assert _round_trip(Recording((trial,)), d) == Recording((trial,))


def test_several_trials_keep_their_order_units_and_metadata(tmp_path):
    trials = (
        _trial("second", n=7, seed=1, kp=2.0),
        _trial("first", n=5, seed=2, source="a.mat"),
        Trial(
            "walk", "walking", "rotary", [0.0, 0.5, 1.0], {"knee.torque": Channel([1, 2, 3], "N m")}
        ),
    )
    back = _round_trip(Recording(trials, {"session": 3}), tmp_path)
    assert [t.name for t in back.trials] == ["second", "first", "walk"]
    assert back.trials[2].channels["knee.torque"].unit == "N m"
    assert dict(back.trials[0].metadata) == {"kp": 2.0}
    assert dict(back.metadata) == {"session": 3}
    assert back == Recording(trials, {"session": 3})


def test_foxglove_layout_json_schema_topics_and_log_times(tmp_path):
    trial = _trial("swing", n=5, start=-0.5)  # starts before t = 0: log times are shifted
    path = tmp_path / "r.mcap"
    write_recording(path, Recording((trial,)))
    with open(path, "rb") as f:
        reader = make_reader(f)
        messages = list(reader.iter_messages())
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    schema, channel, _ = messages[0]
    assert channel.topic == "/trials/swing" and channel.message_encoding == "json"
    assert schema.encoding == "jsonschema"
    properties = json.loads(schema.data)["properties"]
    assert properties["t"]["description"] == "time [s]"
    assert properties["torque"]["description"] == "torque [N m]"
    samples = [json.loads(m.data) for _, _, m in messages]
    assert [s["t"] for s in samples] == trial.time.tolist()
    log_times = [m.log_time for _, _, m in messages]
    assert log_times == [round((t - trial.time[0]) * 1e9) for t in trial.time]
    assert json.loads(metadata["diffsim.recording"]["trials"]) == ["swing"]
    assert json.loads(metadata["diffsim.trial.swing"]["units"]) == {
        "position": "rad",
        "torque": "N m",
    }


def test_non_finite_values_are_refused_before_writing(tmp_path):
    bad = Trial(
        "a", "step", "rotary", [0.0, 1.0, 2.0], {"position": Channel([0, np.nan, 1], "rad")}
    )
    with pytest.raises(ValueError, match="'position', sample 1"):
        write_recording(tmp_path / "r.mcap", Recording((bad,)))
    assert list(tmp_path.iterdir()) == []


def test_metadata_that_would_not_read_back_equal_is_refused(tmp_path):
    trial = _trial(gains=(1.0, 2.0))  # a tuple reads back as a list
    with pytest.raises(ValueError, match="read back equal"):
        write_recording(tmp_path / "r.mcap", Recording((trial,)))


def test_existing_file_is_replaced_only_with_force(tmp_path):
    path = tmp_path / "r.mcap"
    write_recording(path, Recording((_trial(seed=1),)))
    with pytest.raises(InputError, match="exists"):
        write_recording(path, Recording((_trial(seed=2),)))
    assert read_recording(path) == Recording((_trial(seed=1),))
    write_recording(path, Recording((_trial(seed=2),)), force=True)
    assert read_recording(path) == Recording((_trial(seed=2),))


@pytest.fixture
def small_file(tmp_path):
    path = tmp_path / "good.mcap"
    write_recording(path, Recording((_trial(n=3, kp=1.0),)))
    return path.read_bytes()


def _assert_refused(tmp_path, data, name="bad.mcap"):
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(InputError) as e:
        read_recording(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)
    return str(e.value)


def test_truncated_files_are_refused(tmp_path, small_file):
    cuts = np.random.default_rng(0).integers(0, len(small_file), 60).tolist()
    for cut in [0, 1, 8, len(small_file) - 1, *cuts]:
        _assert_refused(tmp_path, small_file[:cut])


def test_every_flipped_bit_is_refused(tmp_path, small_file):
    # Every byte, one bit each (the bit varies): CRCs, framing and magic leave no hole.
    for i in range(len(small_file)):
        data = bytearray(small_file)
        data[i] ^= 1 << (i % 8)
        _assert_refused(tmp_path, bytes(data))


def test_non_mcap_files_are_refused(tmp_path):
    assert "MCAP" in _assert_refused(tmp_path, b"time,position\n0,1\n", "log.csv")
    _assert_refused(tmp_path, b"")
    with pytest.raises(InputError, match="cannot read"):
        read_recording(tmp_path / "missing.mcap")


def _rewrite(path, out, *, schema_encoding="jsonschema", schema_data=None, keep_metadata=True):
    """Copy a diffsim MCAP, replacing its schema (what another tool might have written)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        messages = list(reader.iter_messages())
        metadata = list(reader.iter_metadata())
    with open(out, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema, channel, _ = messages[0]
        sid = writer.register_schema(schema.name, schema_encoding, schema_data or schema.data)
        cid = writer.register_channel(channel.topic, channel.message_encoding, sid)
        for _, _, m in messages:
            writer.add_message(cid, m.log_time, m.data, m.publish_time)
        for m in metadata if keep_metadata else []:
            writer.add_metadata(m.name, m.metadata)
        writer.finish()


def test_wrong_schema_or_no_diffsim_metadata_is_refused(tmp_path):
    good = tmp_path / "good.mcap"
    write_recording(good, Recording((_trial(),)))
    _rewrite(good, tmp_path / "copy.mcap")
    assert read_recording(tmp_path / "copy.mcap") == Recording((_trial(),))  # the copy is faithful

    _rewrite(good, tmp_path / "ros.mcap", schema_encoding="ros2msg", schema_data=b"float64 t")
    with pytest.raises(InputError, match="jsonschema"):
        read_recording(tmp_path / "ros.mcap")
    schema = {"type": "object", "properties": {"t": {}, "position": {}}}
    _rewrite(good, tmp_path / "short.mcap", schema_data=json.dumps(schema).encode())
    with pytest.raises(InputError, match="schema has properties"):
        read_recording(tmp_path / "short.mcap")
    _rewrite(good, tmp_path / "foreign.mcap", keep_metadata=False)
    with pytest.raises(InputError, match="not a diffsim recording"):
        read_recording(tmp_path / "foreign.mcap")


def test_a_long_trial_writes_and_reads_fast(tmp_path):
    n = 25_000
    rng = np.random.default_rng(0)
    roles = ("position", "reference", "torque", "voltage")
    units = ("m", "m", "N", "V")
    channels = {r: Channel(rng.normal(size=n), u) for r, u in zip(roles, units, strict=True)}
    recording = Recording(
        (Trial("long", "closed_loop", "prismatic", np.arange(n) / 1e3, channels),)
    )
    # CPU seconds, not wall: the bound is about our code, not about the machine's other load.
    start = time.process_time()
    write_recording(tmp_path / "long.mcap", recording)
    back = read_recording(tmp_path / "long.mcap")
    elapsed = time.process_time() - start
    assert back == recording
    assert elapsed < 2.0, f"25k samples x 4 channels took {elapsed:.2f} s"
