"""An MCAP chunk opened with its size bounded by the bytes actually inflated.

mcap's own `breakup_chunk` trusts the compressed frame: `zstandard.decompress` allocates what
the zstd frame header claims, `lz4.frame.decompress` inflates without any limit. A file whose
chunk record says 1 KB while its zstd frame says (or really holds) 1.5 GB would pass a check
of the chunk record and still take the memory. Here the decompressor is read piece by piece and
stopped one byte past the chunk's declared `uncompressed_size`: neither header can make us hold
more than that, and a frame that inflates to any other size is a corrupt file.
"""

from __future__ import annotations

import io
import os
import zlib
from collections.abc import Iterator
from typing import BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader

_PIECE = 1 << 20  # bytes inflated at a time
# What a file may make us inflate: a recording of floats compresses a few times, a zip bomb a
# thousand times and more.
INFLATE_FLOOR = 256 * 2**20  # bytes, whatever the file's size
INFLATE_RATIO = 100  # x the file's size, above the floor
RECORD_LIMIT = 256 * 2**20  # bytes of one top-level record a reader may load (a chunk)


def inflate_limit(size: int) -> int:
    """Bytes all chunks of a file of `size` bytes may inflate to together."""
    return max(INFLATE_FLOOR, INFLATE_RATIO * size)


class ChunkError(ValueError):
    """A chunk that does not inflate to its declared size, or fails its CRC."""


def chunk_records(chunk: Chunk) -> Iterator[Schema | Channel | Message]:
    """The schema, channel and message records of `chunk`, one at a time (others skipped)."""
    data = inflate(chunk)
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ChunkError("chunk CRC mismatch")
    stream = ReadDataStream(io.BytesIO(data))
    readers = {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read}
    while stream.count < len(data):
        opcode, length = stream.read1(), stream.read8()
        if opcode == Opcode.MESSAGE:
            yield Message.read(stream, length)
        elif opcode in readers:
            yield readers[opcode](stream)
        else:
            stream.read(length)


def check_chunks(f: BinaryIO) -> None:
    """`ChunkError` unless every chunk of the MCAP file `f` inflates to its declared size and
    all together to at most `inflate_limit` of the file's size: run first by readers that
    decompress with mcap's own, unbounded code (the ROS 2 bag reader). Leaves `f` at 0."""
    f.seek(0)
    limit, total = inflate_limit(os.fstat(f.fileno()).st_size), 0
    for record in StreamReader(f, emit_chunks=True, record_size_limit=RECORD_LIMIT).records:
        if isinstance(record, Chunk):
            total += record.uncompressed_size
            if total > limit:
                raise ChunkError(
                    f"its chunks inflate to more than {limit / 2**20:.0f} MiB, over "
                    f"{INFLATE_RATIO} x the file's size: a compression bomb?"
                )
            inflate(record)
    f.seek(0)


def inflate(chunk: Chunk) -> bytes:
    """The chunk's records, exactly `chunk.uncompressed_size` bytes, else `ChunkError`."""
    size = chunk.uncompressed_size
    if chunk.compression == "":
        out = bytes(chunk.data[: size + 1])
    elif chunk.compression == "zstd":
        out = _zstd(chunk.data, size + 1)
    elif chunk.compression == "lz4":
        out = _lz4(chunk.data, size + 1)
    else:
        raise ChunkError(f"unknown chunk compression {chunk.compression!r}")
    if len(out) != size:
        amount = "more than" if len(out) > size else "only"
        raise ChunkError(
            f"a {chunk.compression or 'uncompressed'} chunk holds {amount} "
            f"{min(len(out), size)} bytes, its record says {size}"
        )
    return out


def _zstd(data: bytes, limit: int) -> bytes:
    import zstandard

    parts, total = [], 0
    with zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True) as reader:
        while total < limit and (piece := reader.read(min(_PIECE, limit - total))):
            parts.append(piece)
            total += len(piece)
    return b"".join(parts)


def _lz4(data: bytes, limit: int) -> bytes:
    import lz4.frame

    decompressor, parts, total, rest = lz4.frame.LZ4FrameDecompressor(), [], 0, data
    while total < limit and not decompressor.eof:
        piece = decompressor.decompress(rest, max_length=min(_PIECE, limit - total))
        rest = b""  # the decompressor keeps what it has not used
        if not piece:
            break  # a truncated frame
        parts.append(piece)
        total += len(piece)
    return b"".join(parts)
