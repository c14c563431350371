"""A compressed MCAP chunk is inflated only up to the size its chunk record declares, whatever
the compressed frame's own header claims (issue 20: the bomb bound must not trust it).

The reference is mcap's own reader (`zstandard.decompress(data, uncompressed_size)`), which
allocates what the zstd frame header says: 50 MB for the frame below, against a chunk record of
1 000 bytes. Memory is measured with tracemalloc, which sees the bytes objects both allocate.
"""

from __future__ import annotations

import struct
import tracemalloc

import lz4.frame
import mcap.writer
import numpy as np
import pytest
import zstandard
from mcap.records import Chunk

from diffsim._errors import InputError
from diffsim._mcap import read_recording, write_recording
from diffsim._mcap_chunks import ChunkError, inflate
from diffsim._recording import Channel, Recording, Trial

_BIG = 50_000_000  # bytes a frame inflates to, or claims to
_DECLARED = 1000  # bytes its chunk record says


def _peak(f) -> int:
    tracemalloc.start()
    try:
        f()
    except Exception:  # noqa: BLE001 (the error is asserted separately; here only memory)
        pass
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak


def _lying_zstd_header() -> bytes:
    """A frame of 1 000 bytes whose header claims 50 MB: a content-size field (4 bytes, flag 2
    in the frame header descriptor) put into a frame written without one."""
    plain = zstandard.ZstdCompressor(write_content_size=False, write_checksum=False).compress(
        b"x" * _DECLARED
    )
    descriptor = plain[4]
    assert descriptor >> 5 == 0  # no content size, not single-segment: a window byte follows
    framed = plain[:4] + bytes([descriptor | 2 << 6]) + plain[5:6] + struct.pack("<I", _BIG)
    lie = framed + plain[6:]
    assert zstandard.get_frame_parameters(lie).content_size == _BIG
    return lie


def _chunk(compression: str, data: bytes) -> Chunk:
    return Chunk(
        message_start_time=0,
        message_end_time=0,
        uncompressed_size=_DECLARED,
        uncompressed_crc=0,
        compression=compression,
        data=data,
    )


FRAMES = {
    "zstd holds 50 MB": ("zstd", zstandard.ZstdCompressor().compress(b"\0" * _BIG)),
    "zstd header claims 50 MB": ("zstd", _lying_zstd_header()),
    "lz4 holds 50 MB": ("lz4", lz4.frame.compress(b"\0" * _BIG)),
}


@pytest.mark.parametrize("case", FRAMES)
def test_a_frame_inflates_only_to_its_chunks_declared_size(case):
    compression, data = FRAMES[case]
    chunk = _chunk(compression, data)
    with pytest.raises((ChunkError, zstandard.ZstdError)):
        inflate(chunk)
    assert _peak(lambda: inflate(chunk)) < 4 * 2**20


def test_mcaps_own_reader_trusts_the_zstd_frame_header():
    # The hole being closed: mcap's call allocates what the frame header says.
    _, data = FRAMES["zstd header claims 50 MB"]
    assert _peak(lambda: zstandard.decompress(data, _DECLARED)) >= _BIG


def test_a_recording_with_a_bomb_chunk_is_refused_in_bounded_memory(tmp_path, monkeypatch):
    # The writer records each chunk's true size and CRC, then compresses; its frame here holds
    # 50 MB more than the chunk: the chunk record and the data-section CRC still check out.
    compress = zstandard.compress
    monkeypatch.setattr(mcap.writer.zstandard, "compress", lambda d: compress(d + bytes(_BIG)))
    time = np.arange(100) / 100.0
    trial = Trial("a", "chirp", "rotary", time, {"position": Channel(np.sin(time), "rad")}, {})
    out = tmp_path / "bomb.mcap"
    write_recording(out, Recording((trial,)))
    monkeypatch.undo()
    with pytest.raises(InputError, match=r"holds more than \d+ bytes, its record says"):
        read_recording(out)
    assert _peak(lambda: read_recording(out)) < 8 * 2**20


def test_a_ros2_bag_with_a_bomb_chunk_is_refused_before_mcaps_reader(tmp_path, monkeypatch):
    # mcap's own reader (the bag importer's) would inflate the 50 MB; the bound comes first.
    from tests import make_ros2_bag

    compress = zstandard.compress
    monkeypatch.setattr(mcap.writer.zstandard, "compress", lambda d: compress(d + bytes(_BIG)))
    bag = make_ros2_bag.write_bag(tmp_path / "bag.mcap")
    monkeypatch.undo()
    argv = ["position=/joint_states.position[knee]"]
    with pytest.raises(InputError, match=r"holds more than \d+ bytes, its record says"):
        diffsim_import(bag, argv)
    assert _peak(lambda: diffsim_import(bag, argv)) < 8 * 2**20


def diffsim_import(path, channels):
    from diffsim._importers import import_log

    return import_log(path, kind="chirp", channels=channels)
