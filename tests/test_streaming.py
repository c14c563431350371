"""Large logs are imported, written and read in blocks: `diffsim import` and `diffsim inspect`
take memory that does not grow with the log (the values wait in a temporary file); the readers
that return whole arrays grow with the float64 values only, never with the file's text, its
JSON messages or Python floats per sample (issue 20).

Measured with tracemalloc (numpy reports its buffers to it), with the block sizes cut to 200
rows so that files of a few thousand rows span many blocks and the test stays fast. The
growth of the peak from N to 2 N rows, per added row, is what a reader costs per sample; the
whole-file readers this replaced cost 465 (import), 64 (write) and 200 (read) bytes a row of a
(t, q) log, measured the same way at 100 000 and 200 000 rows."""

from __future__ import annotations

import tracemalloc
import warnings

import numpy as np
import pytest

from diffsim import _mcap, _mcap_samples
from diffsim._importers import import_log, import_log_to
from diffsim._mcap import read_recording, summarise_recording, write_recording
from diffsim.importers import clock, spill, text

_SMALL = 4_000
_BLOCK = 200


def _csv(path, rows: int):
    t = np.arange(rows) / 1000.0
    np.savetxt(path, np.c_[t, np.sin(t)], delimiter=",", header="t,q", comments="", fmt="%.9g")
    return path


def _peak(f):
    tracemalloc.start()
    try:
        out = f()
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _small_blocks(monkeypatch):
    for module, name in (
        (text, "_BLOCK"),
        (_mcap, "_ROWS"),
        (_mcap_samples, "_ROWS"),
        (spill, "ROWS"),
        (clock, "_EXACT"),  # the median selected on the floats' bits, not in memory
    ):
        monkeypatch.setattr(module, name, _BLOCK)
    # MCAP chunks are built in memory (bytes and an index per message) up to their size: 16 KiB
    # chunks, a few hundred messages each, so that these files make many of them.
    monkeypatch.setattr(_mcap, "_CHUNK_SIZE", 16 * 1024)


def test_import_and_inspect_take_the_same_memory_for_twice_the_rows(tmp_path, monkeypatch):
    _small_blocks(monkeypatch)
    peaks = {}
    for rows in (_SMALL, 2 * _SMALL):
        log = _csv(tmp_path / f"log{rows}.csv", rows)
        out = tmp_path / f"log{rows}.mcap"
        _, imported = _peak(
            lambda log=log, out=out: import_log_to(
                out, log, kind="chirp", channels=["time=t", "position=q"]
            )
        )
        (summary,), inspected = _peak(lambda out=out: summarise_recording(out))
        assert summary["samples"] == rows
        peaks[rows] = np.array([imported, inspected])
    # What may still grow: an index entry of each 16 KiB chunk, which mcap keeps for the
    # summary (measured from N to 4 N: import -34 KB to +1 KB, noise; inspect +1.6 to +2.6 KB,
    # 0.2 bytes a row). The whole-array readers grow by 2 to 8 KB per 100 rows (below); the
    # import's 74 bytes a row that this replaced, by 300 KB from N to 2 N.
    growth = peaks[2 * _SMALL] - peaks[_SMALL]
    assert growth[0] < 4_000, f"import grew by {growth[0]} bytes from {_SMALL} to {2 * _SMALL} rows"
    assert growth[1] < 8_000, (
        f"inspect grew by {growth[1]} bytes from {_SMALL} to {2 * _SMALL} rows"
    )


def test_the_summary_is_what_the_whole_arrays_give(tmp_path, monkeypatch):
    # A jittered clock with gaps, in blocks of 200: the streamed median, gaps, jitter and
    # ranges against numpy's of the whole trial.
    _small_blocks(monkeypatch)
    rng = np.random.default_rng(3)
    n = 3_001
    step = 1e-3 * (1 + 0.01 * rng.standard_normal(n))
    step[[7, 1200, 2999]] = 0.004
    t = np.cumsum(step)
    log = tmp_path / "j.csv"
    np.savetxt(
        log,
        np.c_[t, np.sin(t), rng.normal(size=n)],
        delimiter=",",
        header="t,q,u",
        comments="",
        fmt="%.12g",
    )
    out = tmp_path / "j.mcap"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        import_log_to(out, log, kind="chirp", channels=["time=t", "position=q", "torque=u"])
    assert {type(w.message) for w in caught} == {clock.GapWarning, clock.JitterWarning}
    assert "between line 8 (t = " in str(caught[0].message)  # the first gap, by its line
    (s,) = summarise_recording(out)
    trial = read_recording(out).trials[0]
    spacing = np.diff(trial.time)
    median = np.median(spacing)
    gaps = np.flatnonzero(spacing > 1.5 * median)
    kept = np.delete(np.abs(spacing / median - 1), gaps)
    assert s["rate"] == 1 / median
    assert s["gaps"] == [{"time": trial.time[k], "length": spacing[k]} for k in gaps]
    assert list(gaps) == [6, 1199, 2998]  # the steps into samples 7, 1200, 2999
    assert s["jitter"] == pytest.approx(np.sqrt(np.mean(kept**2)), rel=1e-12)
    assert s["duration"] == trial.time[-1] - trial.time[0] and s["samples"] == n
    for role in ("position", "torque"):
        values = trial[role]
        assert s["channels"][role] == {
            "unit": trial.channels[role].unit,
            "min": values.min(),
            "max": values.max(),
        }


@pytest.mark.parametrize("seed", range(4))
def test_the_median_spacing_in_blocks_is_numpys(seed, monkeypatch):
    monkeypatch.setattr(clock, "_EXACT", 50)
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1_000, 3_000))
    steps = [
        rng.uniform(0.5, 1.5, n) * 1e-3,  # all distinct
        np.full(n, 1e-3),  # one value: the fourth digit decides
        np.where(rng.random(n) < 0.3, 2e-3, 1e-3) * (1 + 1e-6 * rng.standard_normal(n)),
        rng.choice([1e-3, 1e-3 + 2e-19, 1e-3 - 2e-19], n),  # neighbouring floats
    ][seed]
    t = np.cumsum(steps)
    blocks = lambda: [t[k : k + 97] for k in range(0, n, 97)]  # noqa: E731
    assert clock.median_spacing(blocks) == np.median(np.diff(t))
    assert clock.streamed_clock(blocks).worst_at == clock.clock(t).worst_at


def test_memory_per_row_is_a_few_floats_in_every_step(tmp_path, monkeypatch):
    _small_blocks(monkeypatch)
    peaks = {}
    for rows in (_SMALL, 2 * _SMALL):
        log = _csv(tmp_path / f"log{rows}.csv", rows)
        out = tmp_path / f"log{rows}.mcap"
        recording, imported = _peak(
            lambda log=log: import_log(log, kind="chirp", channels=["time=t", "position=q"])
        )
        _, written = _peak(lambda r=recording, out=out: write_recording(out, r))
        back, read = _peak(lambda out=out: read_recording(out))
        assert back == recording  # the blocks join up: every sample, to the bit
        peaks[rows] = np.array([imported, written, read])
    per_row = (peaks[2 * _SMALL] - peaks[_SMALL]) / _SMALL
    # The values a (t, q) trial must hold are 16 bytes a row; each step keeps a few copies of
    # them (scaled values, the Trial's own copy, the line of each sample for error messages),
    # never a string or a Python float per sample.
    import_, write, read = per_row
    assert import_ < 100, f"import costs {import_:.0f} bytes a row"
    # mcap's writer keeps an index entry of each chunk, a few of a message, for the summary.
    assert write < 24, f"writing costs {write:.0f} bytes a row"
    assert read < 80, f"reading costs {read:.0f} bytes a row"


@pytest.mark.parametrize("bad_line", [1, 1500, 2999])
def test_a_bad_cell_in_any_block_is_named_by_its_line(tmp_path, monkeypatch, bad_line):
    # Blocks of 200 rows: the cell is in the first, a middle or the last block; its line
    # number (the header is line 1) must not be counted from the block.
    monkeypatch.setattr(text, "_BLOCK", _BLOCK)
    lines = ["t,q", *(f"{k / 1000},{k}" for k in range(3000))]
    lines[bad_line] = lines[bad_line].split(",")[0] + ",oops"
    log = tmp_path / "log.csv"
    log.write_text("\n".join(lines) + "\n")
    with pytest.raises(Exception, match=rf"column 1 \('q'\), line {bad_line + 1}: 'oops'"):
        import_log(log, kind="chirp", channels=["time=t", "position=q"])


def test_a_ragged_row_in_a_later_block_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(text, "_BLOCK", _BLOCK)
    lines = ["t,q", *(f"{k / 1000},{k}" for k in range(3000))]
    lines[2500] += ",7"
    log = tmp_path / "log.csv"
    log.write_text("\n".join(lines) + "\n")
    with pytest.raises(Exception, match="line 2501: 3 column"):
        import_log(log, kind="chirp", channels=["time=t", "position=q"])


def test_decimal_commas_are_found_past_the_first_block(tmp_path, monkeypatch):
    # Integer pairs for 2 000 rows, then "0,05": the fraction's leading zero gives it away.
    monkeypatch.setattr(text, "_BLOCK", _BLOCK)
    lines = [f"{k},{k % 7 + 1}" for k in range(2000)] + ["0,05", "0,06"]
    log = tmp_path / "log.csv"
    log.write_text("\n".join(lines) + "\n")
    with pytest.raises(Exception, match="line 2001: 0,05 looks like one number"):
        import_log(log, kind="chirp", channels=["position=0"], rate=100.0)
