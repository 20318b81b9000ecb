"""MCAP records in a buffer (an ``mmap`` of the file or a decompressed chunk), parsed by the
``mcap`` library (:func:`parse`) inside bounds this module checks first.

The reader finds records by their headers (:func:`record_header`) and hands each body to the
library's record types (``mcap.records``); whatever the library raises on a malformed body becomes
one exception, :class:`MalformedError`. Two records are read here instead, for the same-run
reasons in docs/architecture.md: a chunk's header without copying its data (the library's
``Chunk.read`` copies the whole chunk), and a message index as the bounds of its entries, which
the reader turns into arrays at once (the library builds one tuple per message).
Offsets are byte positions in the buffer; record layouts follow the MCAP specification, version 0.
"""

from __future__ import annotations

import io
import mmap
import struct
from dataclasses import dataclass, field
from typing import TypeVar

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import ChunkIndex
from mcap.writer import MCAP0_MAGIC

Buf = bytes | memoryview | mmap.mmap

MAGIC = MCAP0_MAGIC

OP_HEADER = int(Opcode.HEADER)
OP_FOOTER = int(Opcode.FOOTER)
OP_SCHEMA = int(Opcode.SCHEMA)
OP_CHANNEL = int(Opcode.CHANNEL)
OP_MESSAGE = int(Opcode.MESSAGE)
OP_CHUNK = int(Opcode.CHUNK)
OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)
OP_CHUNK_INDEX = int(Opcode.CHUNK_INDEX)
OP_STATISTICS = int(Opcode.STATISTICS)
OP_METADATA = int(Opcode.METADATA)
OP_METADATA_INDEX = int(Opcode.METADATA_INDEX)
OP_DATA_END = int(Opcode.DATA_END)
OP_SUMMARY_OFFSET = int(Opcode.SUMMARY_OFFSET)

RECORD_HEADER = struct.Struct("<BQ")  # opcode, body length
MESSAGE_HEADER = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
FOOTER_SIZE = 1 + 8 + 20  # a footer record: opcode, length, 8 + 8 + 4 bytes

_U64 = struct.Struct("<Q")
_CHUNK_FIXED = struct.Struct("<QQQII")  # start, end, uncompressed size, CRC, compression length
_INDEX_FIXED = struct.Struct("<HI")  # channel id, entries length
R = TypeVar("R")

KIND = {int(op): op.name.lower().replace("_", " ") for op in Opcode}


class MalformedError(Exception):
    """A record that does not parse inside its bounds (internal to :mod:`sonarcal.logs.rosio`)."""


@dataclass
class ChunkRef:
    """Where one chunk lies in the file and what its header (or the summary's index) says."""

    record_offset: int
    record_end: int
    start_time: int
    end_time: int
    compression: str
    data_offset: int
    data_length: int
    uncompressed_size: int
    crc: int
    indexes: dict[int, int] = field(default_factory=dict)  # channel id -> message index offset
    index_end: int = 0  # file offset after this chunk's message index records

    @property
    def bytes_in_file(self) -> int:
        return max(self.index_end, self.record_end) - self.record_offset


@dataclass
class RunRef:
    """A stretch of top-level (unchunked) records holding messages."""

    record_offset: int
    record_end: int
    start_time: int
    end_time: int
    count: int

    @property
    def bytes_in_file(self) -> int:
        return self.record_end - self.record_offset


Block = ChunkRef | RunRef


def record_header(buf: Buf, pos: int, end: int) -> tuple[int, int, int]:
    """``(opcode, body_start, body_end)`` of the record at ``pos``; MalformedError past ``end``."""
    end = min(end, len(buf))
    if pos < 0 or pos + 9 > end:
        raise MalformedError(f"a record header runs past byte {end}")
    opcode, length = RECORD_HEADER.unpack_from(buf, pos)
    body = pos + 9
    if body + length > end:
        raise MalformedError(f"a {KIND.get(opcode, 'record')} record runs past byte {end}")
    return opcode, body, body + length


def parse(kind: type[R], buf: Buf, body: int, end: int) -> R:
    """The ``mcap.records`` record ``kind`` whose body is ``buf[body:end]``, parsed by the library.

    Raises:
        MalformedError: the body does not parse (a field past its end, a string not UTF-8).
    """
    stream = ReadDataStream(io.BytesIO(buf[body:end]))
    try:
        record: R = kind.read(stream)  # type: ignore[attr-defined]
    except (McapError, struct.error) as err:  # a read past the end: the library's or struct's
        raise MalformedError(f"a field runs past the end of its record at byte {body - 9}") from err
    except UnicodeDecodeError as err:
        raise MalformedError(
            f"a string that is not UTF-8 in the record at byte {body - 9}"
        ) from err
    return record


def chunk_ref(index: ChunkIndex) -> ChunkRef:
    """Where the summary's chunk index says its chunk lies (its CRC is in the chunk's header)."""
    offset = index.chunk_start_offset
    header = 9 + 8 + 8 + 8 + 4 + 4 + len(index.compression.encode()) + 8
    return ChunkRef(
        record_offset=offset,
        record_end=offset + index.chunk_length,
        start_time=index.message_start_time,
        end_time=index.message_end_time,
        compression=index.compression,
        data_offset=offset + header,
        data_length=index.compressed_size,
        uncompressed_size=index.uncompressed_size,
        crc=-1,  # not in the index: read from the chunk's own header
        indexes=dict(index.message_index_offsets),
        index_end=offset + index.chunk_length + index.message_index_length,
    )


def read_chunk_header(buf: Buf, pos: int, body: int, end: int) -> ChunkRef:
    """The chunk record at ``pos`` (body ``[body, end)``), without touching its data."""
    if body + _CHUNK_FIXED.size + 4 > end:
        raise MalformedError(f"a chunk header runs past the end of its record at byte {pos}")
    start, stop, uncompressed, crc, name_length = _CHUNK_FIXED.unpack_from(buf, body)
    data = body + _CHUNK_FIXED.size + name_length + 8
    if data > end:
        raise MalformedError(f"a chunk header runs past the end of its record at byte {pos}")
    try:
        compression = bytes(buf[data - 8 - name_length : data - 8]).decode()
    except UnicodeDecodeError as err:
        raise MalformedError(f"a chunk's compression name is not UTF-8 at byte {pos}") from err
    (length,) = _U64.unpack_from(buf, data - 8)
    if data + length > end:
        raise MalformedError(f"a chunk's data runs past the end of its record at byte {pos}")
    return ChunkRef(pos, end, start, stop, compression, data, length, uncompressed, crc)


def read_message_index(buf: Buf, body: int, end: int) -> tuple[int, int, int]:
    """``(channel_id, entries_start, entries_end)``: 16-byte (log time, offset) entries."""
    if body + 6 > end:
        raise MalformedError(f"a message index runs past the end of its record at byte {body}")
    channel_id, n = _INDEX_FIXED.unpack_from(buf, body)
    if n % 16 or body + 6 + n > end:
        raise MalformedError(f"a message index of {n} bytes does not fit its record")
    return channel_id, body + 6, body + 6 + n
