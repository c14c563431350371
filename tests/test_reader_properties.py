"""Properties of the CSV, MAT and MCAP readers, over random logs and random corruptions.

- A random valid log (any finite doubles, any delimiter, with or without a header; MAT
  variables of any numeric dtype, row or column vectors) goes import -> write -> read and
  comes back equal to the bit.
- A random recording corrupted anywhere (truncated at any byte, bits flipped anywhere) is
  read with every CRC checked: an `InputError` naming the file on one line, or, only where the
  flips hit bytes no record reads, the very same recording. Never a traceback, never a
  silently different signal.
- CSV and MAT (v5) logs carry no checksum (and scipy's MAT reader segfaults on some corrupt
  headers, which is why diffsim runs it in a child process), so a flipped digit is a different valid number;
  there the property is: an `InputError`, or a recording that is valid (finite, strictly
  increasing time, equal lengths) and itself round-trips. Never a traceback.
"""

from __future__ import annotations

import io
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from diffsim._errors import InputError
from diffsim._importers import import_log
from diffsim._mcap import read_recording, write_recording
from diffsim._recording import Channel, Recording, Trial

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
# Each MAT read runs scipy in a child process (a few tenths of a second): fewer examples.
MAT_SETTINGS = settings(SETTINGS, max_examples=15)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def signals(draw, min_size=2, max_size=30):
    """(time [n] strictly increasing, position [n], torque [n]) as float64."""
    n = draw(st.integers(min_size, max_size))
    start = draw(st.floats(-1e4, 1e4))
    steps = draw(arrays(np.float64, n, elements=st.floats(1e-6, 10.0)))
    time = start + np.cumsum(steps)
    assume(np.all(np.diff(time) > 0))
    position = draw(arrays(np.float64, n, elements=finite))
    torque = draw(arrays(np.float64, n, elements=finite))
    return time, position, torque


def _import(path: Path, channels, **kwargs) -> Recording:
    with warnings.catch_warnings():  # degrees and gaps warnings: random angles look like both
        warnings.simplefilter("ignore")
        return import_log(path, kind="chirp", channels=channels, **kwargs)


def _write_read(recording: Recording, directory: Path) -> Recording:
    path = directory / "r.mcap"
    write_recording(path, recording, force=True)
    return read_recording(path)


def _bits(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def _assert_valid(recording: Recording) -> None:
    for trial in recording.trials:
        assert trial.time.size >= 2 and np.all(np.diff(trial.time) > 0)
        for channel in trial.channels.values():
            assert channel.values.shape == trial.time.shape
            assert np.all(np.isfinite(channel.values))


# -- valid logs round-trip ----------------------------------------------------------------------


def _csv_text(time, position, torque, delimiter: str, header: bool, order) -> str:
    columns = {"t": time, "q": position, "u": torque}
    names = [list(columns)[j] for j in order]
    rows = [delimiter.join(names)] if header else []
    for k in range(time.size):
        rows.append(delimiter.join(repr(float(columns[c][k])) for c in names))
    return "\n".join(rows) + "\n"


@SETTINGS
@given(
    data=signals(),
    delimiter=st.sampled_from([",", "\t", ";", " ", "   "]),
    header=st.booleans(),
    order=st.permutations([0, 1, 2]),
)
def test_any_valid_csv_round_trips_exactly(data, delimiter, header, order):
    time, position, torque = data
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        src = d / "log.csv"
        src.write_text(_csv_text(time, position, torque, delimiter, header, order))
        source = {name: name if header else str(order.index(j)) for j, name in enumerate("tqu")}
        channels = [f"time={source['t']}", f"position={source['q']}", f"torque={source['u']}"]
        recording = _import(src, channels, joint="prismatic")
        trial = recording.trials[0]
        assert np.array_equal(_bits(trial.time), _bits(time))
        assert np.array_equal(_bits(trial["position"]), _bits(position))
        assert np.array_equal(_bits(trial["torque"]), _bits(torque))
        assert _write_read(recording, d) == recording


@MAT_SETTINGS
@given(
    data=signals(),
    dtype=st.sampled_from([np.float64, np.float32, np.int16, np.int32, np.uint8]),
    column=st.booleans(),
    compress=st.booleans(),
)
def test_any_valid_mat_file_round_trips_exactly(data, dtype, column, compress):
    time, position, torque = data
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        position = np.clip(np.round(position), info.min, info.max)
        torque = np.clip(np.round(torque), info.min, info.max)
    else:
        info = np.finfo(dtype)
        position = np.clip(position, -info.max, info.max)
        torque = np.clip(torque, -info.max / 4, info.max / 4)  # times the gain 2.5: finite
    q, u = position.astype(dtype), torque.astype(dtype)
    shape = (-1, 1) if column else (1, -1)
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        src = d / "log.mat"
        variables = {"t": time.reshape(shape), "q": q.reshape(shape), "u": u, "gain": 2.5}
        scipy.io.savemat(src, variables, do_compression=compress)
        recording = _import(src, ["time=t", "position=q", "torque=u*gain"])
        trial = recording.trials[0]
        assert np.array_equal(_bits(trial.time), _bits(time))
        assert np.array_equal(_bits(trial["position"]), _bits(q.astype(np.float64)))
        assert np.array_equal(_bits(trial["torque"]), _bits(u.astype(np.float64) * 2.5))
        assert dict(trial.metadata["constants"]) == {"gain": 2.5}
        assert _write_read(recording, d) == recording


ROLES = ["position", "reference", "torque", "velocity", "current", "knee.position"]
UNITS = {"position": "rad", "reference": "rad", "torque": "N m", "velocity": "rad/s"}
metadata = st.dictionaries(
    st.text(max_size=8),
    st.none() | st.booleans() | st.integers(-(2**53), 2**53) | finite | st.text(max_size=8),
    max_size=4,
)


@st.composite
def recordings(draw):
    trials = []
    for i in range(draw(st.integers(1, 3))):
        time, *_ = draw(signals(max_size=20))
        roles = draw(st.lists(st.sampled_from(ROLES), min_size=1, max_size=4, unique=True))
        channels = {
            r: Channel(draw(arrays(np.float64, time.size, elements=finite)), UNITS.get(r, "A"))
            for r in roles
        }
        kind = draw(st.sampled_from(["chirp", "step", "free_swing", "walking"]))
        joint = draw(st.sampled_from(["rotary", "prismatic"]))
        trials.append(Trial(f"trial {i}", kind, joint, time, channels, draw(metadata)))
    return Recording(tuple(trials), draw(metadata))


@SETTINGS
@given(recording=recordings())
def test_any_recording_round_trips_exactly(recording):
    with tempfile.TemporaryDirectory() as d:
        assert _write_read(recording, Path(d)) == recording


# -- corruptions --------------------------------------------------------------------------------


@st.composite
def corruptions(draw, size: int):
    """('truncate', at) or ('flip', [(byte, bit), ...]) for a file of `size` bytes."""
    if draw(st.booleans()):
        return ("truncate", draw(st.integers(0, size - 1)))
    flips = draw(
        st.lists(st.tuples(st.integers(0, size - 1), st.integers(0, 7)), min_size=1, max_size=3)
    )
    return ("flip", flips)


def _corrupt(data: bytes, corruption) -> bytes:
    how, where = corruption
    if how == "truncate":
        return data[:where]
    out = bytearray(data)
    for byte, bit in where:
        out[byte] ^= 1 << bit
    return bytes(out)


def _read_or_refuse(read, path: Path):
    """The reader's result, or None if it raised a one-line InputError naming `path`."""
    try:
        back = read(path)
    except InputError as e:
        assert str(path) in str(e) and "\n" not in str(e)
        event("refused")
        return None
    event("read")  # --hypothesis-show-statistics: how often each
    return back


@SETTINGS
@given(recording=recordings(), data=st.data())
def test_a_corrupt_recording_is_refused_or_read_unchanged(recording, data):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "r.mcap"
        write_recording(path, recording)
        good = path.read_bytes()
        corruption = data.draw(corruptions(len(good)))
        bad = _corrupt(good, corruption)
        assume(bad != good)  # two flips of one bit cancel
        path.write_bytes(bad)
        back = _read_or_refuse(read_recording, path)
        assert back is None or back == recording, f"{corruption} gave a different recording"


@SETTINGS
@given(data=signals(max_size=15), corruption=st.data())
def test_a_corrupt_csv_is_refused_or_gives_a_valid_recording(data, corruption):
    text = _csv_text(*data, ",", True, [0, 1, 2]).encode()
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "log.csv"
        path.write_bytes(_corrupt(text, corruption.draw(corruptions(len(text)))))
        back = _read_or_refuse(lambda p: _import(p, ["time=t", "position=q", "torque=u"]), path)
        if back is not None:
            _assert_valid(back)
            assert _write_read(back, Path(d)) == back


@MAT_SETTINGS
@given(data=signals(max_size=15), compress=st.booleans(), corruption=st.data())
def test_a_corrupt_mat_file_is_refused_or_gives_a_valid_recording(data, compress, corruption):
    time, position, torque = data
    f = io.BytesIO()
    scipy.io.savemat(f, {"t": time, "q": position, "u": torque}, do_compression=compress)
    good = f.getvalue()
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "log.mat"
        path.write_bytes(_corrupt(good, corruption.draw(corruptions(len(good)))))
        with warnings.catch_warnings():  # scipy warns of odd headers on its way to failing
            warnings.simplefilter("ignore")
            back = _read_or_refuse(lambda p: _import(p, ["time=t", "position=q", "torque=u"]), path)
        if back is not None:
            _assert_valid(back)
            assert _write_read(back, Path(d)) == back


def test_the_corruptions_are_not_all_refused_for_the_wrong_reason(tmp_path):
    # The corruption properties would hold for a reader that refuses everything; this one
    # reads every uncorrupted file the strategies above make.
    time = np.arange(5) * 0.1
    recording = Recording(
        (Trial("a", "step", "rotary", time, {"position": Channel(time**2, "rad")}),)
    )
    assert _write_read(recording, tmp_path) == recording
    src = tmp_path / "log.csv"
    src.write_text(_csv_text(time, time**2, -time, ",", True, [0, 1, 2]))
    assert _import(src, ["time=t", "position=q", "torque=u"]).trials[0]["torque"].tolist() == (
        (-time).tolist()
    )


pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")
