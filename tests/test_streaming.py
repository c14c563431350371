"""Large logs are imported, written and read in blocks: memory grows with the float64 values
only, never with the file's text, its JSON messages or Python floats per sample (issue 20).

Measured with tracemalloc (numpy reports its buffers to it), with the block sizes cut to 200
rows so that files of a few thousand rows span many blocks and the test stays fast. The
growth of the peak from N to 2 N rows, per added row, is what a reader costs per sample; the
whole-file readers this replaced cost 465 (import), 64 (write) and 200 (read) bytes a row of a
(t, q) log, measured the same way at 100 000 and 200 000 rows."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from diffsim import _mcap, _mcap_samples
from diffsim._importers import import_log
from diffsim._mcap import read_recording, write_recording
from diffsim.importers import text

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


def test_memory_per_row_is_a_few_floats_in_every_step(tmp_path, monkeypatch):
    for module, name in ((text, "_BLOCK"), (_mcap, "_ROWS"), (_mcap_samples, "_ROWS")):
        monkeypatch.setattr(module, name, _BLOCK)
    # MCAP chunks are built in memory (bytes and an index per message) up to their size: 16 KiB
    # chunks, a few hundred messages each, so that these files make many of them.
    monkeypatch.setattr(_mcap, "_CHUNK_SIZE", 16 * 1024)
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
