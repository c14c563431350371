"""An MCAP file's byte-level structure, checked before and while its records are read: the
magic bytes at both ends, the footer, the top-level record lengths, the summary's CRC, and the
record stream with chunks inflated under a bound (`_mcap_chunks`). Every failure is one
`InputError` naming the file; the meaning of the records is `_mcap`'s."""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from mcap.records import Chunk, DataEnd, Footer
from mcap.stream_reader import StreamReader

from ._errors import InputError
from ._mcap_chunks import INFLATE_RATIO, RECORD_LIMIT, chunk_records, inflate_limit

MAGIC = b"\x89MCAP0\r\n"
_MAGIC_AND_CRC = 8 + 4  # the file ends with the footer's summary CRC, then the 8-byte magic


def check_file(f: BinaryIO, size: int, path: Path) -> None:
    """The magic bytes, the footer, the record lengths and the summary CRC of an open file of
    `size` bytes; leaves it at its start."""
    head = f.read(len(MAGIC))
    f.seek(max(0, size - len(MAGIC)))
    if size < 2 * len(MAGIC) + 29 or head != MAGIC or f.read() != MAGIC:
        raise InputError(
            "not a readable MCAP file (corrupt or truncated?): it does not begin and end "
            "with the MCAP magic bytes",
            path=path,
        )
    footer = _footer(f, size, path)
    _check_framing(f, size, path)
    _check_summary_crc(f, size, footer, path)
    f.seek(0)


def records(f: BinaryIO, size: int, path: Path) -> Iterator:
    """Every record of the file, chunks opened (their inflated size bounded first, and by the
    bytes actually inflated), with each CRC checked; a generator, so that a record is dropped
    once the reader has used it."""
    limit, inflated = inflate_limit(size), 0
    footers, data_end = 0, False
    reader = StreamReader(f, validate_crcs=True, emit_chunks=True, record_size_limit=RECORD_LIMIT)
    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                inflated += record.uncompressed_size
                if inflated > limit:
                    raise InputError(
                        f"its chunks inflate to more than {limit / 2**20:.0f} MiB, over "
                        f"{INFLATE_RATIO} x the file's {size} bytes: a compression bomb?",
                        path=path,
                    )
                yield from chunk_records(record)
                continue
            footers += isinstance(record, Footer)
            data_end |= isinstance(record, DataEnd)
            yield record
    except InputError:
        raise
    # The mcap library signals corrupt bytes with many types (McapError, its CRC ValueError,
    # struct.error, the decompressors' errors, EOFError, ...); all mean the same to the user.
    except Exception as e:  # noqa: BLE001
        raise InputError(
            f"not a readable MCAP file (corrupt or truncated?): {why(e)}", path=path
        ) from None
    if footers != 1:
        raise InputError("not a complete MCAP file (no footer: truncated?)", path=path)
    # The reader checks the data-section CRC only when it meets the DataEnd record; a flipped
    # opcode would make it skip that record, and the check, silently. (A CRC of 0 means "not
    # computed", which other writers may do; diffsim's own files always carry one.)
    if not data_end:
        raise InputError("corrupt MCAP file: no DataEnd record", path=path)


def _check_framing(f: BinaryIO, size: int, path: Path) -> None:
    # The reader trusts a record's fields over its length prefix, and the DataEnd record's own
    # prefix lies outside every CRC; walking the top-level lengths catches a flip there too.
    position, end = len(MAGIC), size - len(MAGIC)
    while position + 9 <= end:  # opcode (1 byte) and length (8)
        f.seek(position + 1)
        (length,) = struct.unpack("<Q", f.read(8))
        position += 1 + 8 + length
    if position != end:
        raise InputError("corrupt MCAP file: record lengths do not add up", path=path)


def why(error: Exception) -> str:
    return str(error) or type(error).__name__


def _footer(f: BinaryIO, size: int, path: Path) -> Footer:
    """The footer record, which ends every complete MCAP file just before its magic: opcode
    0x02, length 20, summary start, summary offset start (u64 each) and summary CRC (u32)."""
    at = size - len(MAGIC) - 29
    f.seek(max(0, at))
    data = f.read(29)
    if at < len(MAGIC) or data[0] != 0x02 or struct.unpack_from("<Q", data, 1)[0] != 20:
        raise InputError("not a readable MCAP file (corrupt or truncated?): no footer", path=path)
    start, offset_start, crc = struct.unpack_from("<QQI", data, 9)
    return Footer(summary_start=start, summary_offset_start=offset_start, summary_crc=crc)


def _check_summary_crc(f: BinaryIO, size: int, footer: Footer, path: Path) -> None:
    # The stream reader checks the data section; the summary (indexes, statistics) has its own
    # CRC in the footer, which it leaves alone. A flipped bit there is still a corrupt file.
    if footer.summary_crc == 0 or footer.summary_start == 0:
        return
    end = size - _MAGIC_AND_CRC
    if not 0 < footer.summary_start <= end:
        raise InputError("corrupt MCAP footer (summary offset out of range)", path=path)
    f.seek(footer.summary_start)
    crc, left = 0, end - footer.summary_start
    while left > 0 and (piece := f.read(min(left, 1 << 20))):
        crc, left = zlib.crc32(piece, crc), left - len(piece)
    if crc != footer.summary_crc:
        raise InputError("corrupt MCAP file: summary CRC mismatch", path=path)
