"""MCAP records read straight from a buffer (an ``mmap`` of the file or a decompressed chunk).

Only what the reader needs, parsed with :mod:`struct` against explicit bounds so that a damaged
file raises one exception, :class:`MalformedError`, instead of the mix that ``mcap`` raises.
Offsets are byte positions in the buffer; record layouts follow the MCAP specification, version 0.
"""

from __future__ import annotations

import mmap
import struct
from dataclasses import dataclass, field

Buf = bytes | memoryview | mmap.mmap

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_DATA_END = 0x0F

RECORD_HEADER = struct.Struct("<BQ")  # opcode, body length
MESSAGE_HEADER = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
FOOTER_SIZE = 1 + 8 + 20  # a footer record: opcode, length, 8 + 8 + 4 bytes

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")

KIND = {
    OP_HEADER: "header",
    OP_FOOTER: "footer",
    OP_SCHEMA: "schema",
    OP_CHANNEL: "channel",
    OP_MESSAGE: "message",
    OP_CHUNK: "chunk",
    OP_MESSAGE_INDEX: "message index",
    OP_CHUNK_INDEX: "chunk index",
    0x09: "attachment",
    0x0A: "attachment index",
    OP_STATISTICS: "statistics",
    OP_METADATA: "metadata",
    OP_METADATA_INDEX: "metadata index",
    0x0E: "summary offset",
    OP_DATA_END: "data end",
}


class MalformedError(Exception):
    """A record that does not parse inside its bounds (internal to :mod:`sonarcal.logs.rosio`)."""


class Cursor:
    """Reads little-endian fields from ``buf[pos:end]``; MalformedError past ``end``."""

    __slots__ = ("buf", "end", "pos")

    def __init__(self, buf: Buf, pos: int, end: int) -> None:
        self.buf, self.pos, self.end = buf, pos, min(end, len(buf))

    def _take(self, n: int) -> int:
        start = self.pos
        if n < 0 or start + n > self.end:
            raise MalformedError(f"a field runs past the end of its record at byte {start}")
        self.pos = start + n
        return start

    def u16(self) -> int:
        value: int = _U16.unpack_from(self.buf, self._take(2))[0]
        return value

    def u32(self) -> int:
        value: int = _U32.unpack_from(self.buf, self._take(4))[0]
        return value

    def u64(self) -> int:
        value: int = _U64.unpack_from(self.buf, self._take(8))[0]
        return value

    def raw(self, n: int) -> bytes:
        start = self._take(n)
        return bytes(self.buf[start : start + n])

    def string(self) -> str:
        try:
            return self.raw(self.u32()).decode()
        except UnicodeDecodeError as err:
            raise MalformedError(f"a string that is not UTF-8 at byte {self.pos}") from err

    def string_map(self) -> dict[str, str]:
        end = self.u32() + self.pos
        if end > self.end:
            raise MalformedError(f"a map runs past the end of its record at byte {self.pos}")
        out: dict[str, str] = {}
        while self.pos < end:
            key = self.string()
            out[key] = self.string()
        return out

    def u16_u64_map(self) -> dict[int, int]:
        n = self.u32()
        if n % 10:
            raise MalformedError(f"a map of {n} bytes is not made of 10-byte entries")
        out: dict[int, int] = {}
        for _ in range(n // 10):
            key = self.u16()
            out[key] = self.u64()
        return out


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes = field(repr=False)


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True)
class Statistics:
    message_count: int
    chunk_count: int
    message_start_time: int
    message_end_time: int
    channel_message_counts: dict[int, int]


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


def read_header(buf: Buf, body: int, end: int) -> tuple[str, str]:
    cur = Cursor(buf, body, end)
    return cur.string(), cur.string()


def read_schema(buf: Buf, body: int, end: int) -> Schema:
    cur = Cursor(buf, body, end)
    sid = cur.u16()
    name = cur.string()
    encoding = cur.string()
    data = cur.raw(cur.u32())
    return Schema(sid, name, encoding, data)


def read_channel(buf: Buf, body: int, end: int) -> Channel:
    cur = Cursor(buf, body, end)
    cid = cur.u16()
    sid = cur.u16()
    topic = cur.string()
    encoding = cur.string()
    return Channel(cid, sid, topic, encoding, cur.string_map())


def read_statistics(buf: Buf, body: int, end: int) -> Statistics:
    cur = Cursor(buf, body, end)
    message_count = cur.u64()
    cur.u16()  # schema count
    cur.u32()  # channel count
    cur.u32()  # attachment count
    cur.u32()  # metadata count
    chunk_count = cur.u32()
    start, stop = cur.u64(), cur.u64()
    return Statistics(message_count, chunk_count, start, stop, cur.u16_u64_map())


def read_chunk_index(buf: Buf, body: int, end: int) -> ChunkRef:
    cur = Cursor(buf, body, end)
    start, stop = cur.u64(), cur.u64()
    offset, length = cur.u64(), cur.u64()
    indexes = cur.u16_u64_map()
    index_length = cur.u64()
    compression = cur.string()
    compressed, uncompressed = cur.u64(), cur.u64()
    header = 9 + 8 + 8 + 8 + 4 + 4 + len(compression.encode()) + 8
    return ChunkRef(
        record_offset=offset,
        record_end=offset + length,
        start_time=start,
        end_time=stop,
        compression=compression,
        data_offset=offset + header,
        data_length=compressed,
        uncompressed_size=uncompressed,
        crc=-1,  # not in the index: read from the chunk's own header
        indexes=indexes,
        index_end=offset + length + index_length,
    )


def read_chunk_header(buf: Buf, pos: int, body: int, end: int) -> ChunkRef:
    """The chunk record at ``pos`` (body ``[body, end)``), without touching its data."""
    cur = Cursor(buf, body, end)
    start, stop = cur.u64(), cur.u64()
    uncompressed = cur.u64()
    crc = cur.u32()
    compression = cur.string()
    length = cur.u64()
    data = cur._take(length)
    return ChunkRef(pos, end, start, stop, compression, data, length, uncompressed, crc)


def read_message_index(buf: Buf, body: int, end: int) -> tuple[int, int, int]:
    """``(channel_id, entries_start, entries_end)``: 16-byte (log time, offset) entries."""
    cur = Cursor(buf, body, end)
    channel_id = cur.u16()
    n = cur.u32()
    if n % 16:
        raise MalformedError(f"a message index of {n} bytes is not made of 16-byte entries")
    start = cur._take(n)
    return channel_id, start, start + n


def read_metadata(buf: Buf, body: int, end: int) -> tuple[str, dict[str, str]]:
    cur = Cursor(buf, body, end)
    return cur.string(), cur.string_map()


def read_metadata_index(buf: Buf, body: int, end: int) -> tuple[int, int]:
    cur = Cursor(buf, body, end)
    return cur.u64(), cur.u64()


def read_footer(buf: Buf, body: int, end: int) -> tuple[int, int, int]:
    cur = Cursor(buf, body, end)
    return cur.u64(), cur.u64(), cur.u32()
