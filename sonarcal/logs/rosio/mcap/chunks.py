"""Decompressing and checking one chunk, and finding the messages inside it in bulk.

A chunk's messages are located from the chunk's message index records when they exist (a few numpy
operations per chunk), each index entry checked against the record it points to; otherwise, or
when an index disagrees with the chunk, by walking the records one by one. Either way the result is
arrays, not one Python object per message.
"""

from __future__ import annotations

import struct
import zlib
from array import array
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass

import lz4.frame
import numpy as np
import zstandard
from mcap.records import Channel, Schema

from ....errors import OutOfMemoryError
from .records import (
    MESSAGE_HEADER,
    OP_CHANNEL,
    OP_MESSAGE,
    OP_SCHEMA,
    RECORD_HEADER,
    Buf,
    ChunkRef,
    MalformedError,
    parse,
)

# opcode, record length, channel id, sequence, log time, publish time: the 31 bytes before a payload
_MESSAGE_DTYPE = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("lt", "<u8"), ("pt", "<u8")]
)
_PREFIX = 31
_ZSTD = zstandard.ZstdDecompressor()
MAX_CHUNK = 4 * 2**30  # the most decompressed bytes a chunk may claim

OnRecord = Callable[[Schema | Channel], None]


class ChunkError(Exception):
    """A chunk that cannot be used; the message says why (internal to
    :mod:`sonarcal.logs.rosio`)."""


@dataclass(frozen=True)
class Found:
    """Messages located in a buffer: channel ids, log times (ns), payload offsets and lengths."""

    channel: np.ndarray  # (n,) uint16
    log_time: np.ndarray  # (n,) int64 ns
    offset: np.ndarray  # (n,) int64 byte offset of the payload in the buffer
    length: np.ndarray  # (n,) int64 payload bytes

    @staticmethod
    def empty() -> Found:
        z = np.zeros(0, np.int64)
        return Found(np.zeros(0, np.uint16), z, z, z)

    @staticmethod
    def concat(parts: list[Found]) -> Found:
        if len(parts) == 1:
            return parts[0]
        if not parts:
            return Found.empty()
        return Found(
            np.concatenate([p.channel for p in parts]),
            np.concatenate([p.log_time for p in parts]),
            np.concatenate([p.offset for p in parts]),
            np.concatenate([p.length for p in parts]),
        )

    def select(self, channels: Collection[int]) -> Found:
        """The messages of ``channels`` only."""
        keep = np.isin(self.channel, np.fromiter(channels, np.uint16, len(channels)))
        if keep.all():
            return self
        return Found(self.channel[keep], self.log_time[keep], self.offset[keep], self.length[keep])


def inflate(raw: bytes, ref: ChunkRef) -> bytes:
    """The chunk's records, decompressed and checked against its size and CRC."""
    if ref.uncompressed_size > MAX_CHUNK:
        raise ChunkError(f"claims {ref.uncompressed_size:,} bytes of records (more than 4 GiB)")
    try:
        if ref.compression == "":
            data = raw
        elif ref.compression == "zstd":
            data = _ZSTD.decompress(raw, max_output_size=ref.uncompressed_size)
        elif ref.compression == "lz4":
            data = lz4.frame.decompress(raw)
        else:
            raise ChunkError(f"uses compression {ref.compression!r}, which sonarcal cannot read")
    except MemoryError as err:  # the machine's limit, not the file's damage: nothing is salvaged
        raise OutOfMemoryError(
            f"out of memory decompressing a {ref.compression} chunk of "
            f"{ref.uncompressed_size:,} bytes; free memory or read the log on a larger machine"
        ) from err
    except (zstandard.ZstdError, RuntimeError, ValueError, OverflowError) as err:
        raise ChunkError(f"could not be decompressed ({ref.compression}: {err})") from err
    if len(data) != ref.uncompressed_size:
        raise ChunkError(
            f"decompressed to {len(data):,} bytes where its header says {ref.uncompressed_size:,}"
        )
    if ref.crc > 0 and zlib.crc32(data) != ref.crc:
        raise ChunkError("failed its CRC check")
    return data


def walk(data: bytes, start: int, end: int, on_record: OnRecord | None) -> Found:
    """Every message record in ``data[start:end]``, read one record at a time."""
    chans, times = array("H"), array("Q")
    offs, lens = array("q"), array("q")
    header, message = RECORD_HEADER.unpack_from, MESSAGE_HEADER.unpack_from
    pos = start
    try:
        while pos < end:
            if pos + 9 > end:
                raise MalformedError(f"a record header runs past byte {end}")
            opcode, length = header(data, pos)
            body = pos + 9
            nxt = body + length
            if nxt > end:
                raise MalformedError(f"a record runs past byte {end}")
            if opcode == OP_MESSAGE:
                if length < 22:
                    raise MalformedError(f"a message record of {length} bytes")
                channel, _, log_time, _ = message(data, body)
                chans.append(channel)
                times.append(log_time)
                offs.append(body + 22)
                lens.append(length - 22)
            elif on_record is not None and opcode == OP_SCHEMA:
                on_record(parse(Schema, data, body, nxt))
            elif on_record is not None and opcode == OP_CHANNEL:
                on_record(parse(Channel, data, body, nxt))
            pos = nxt
    except struct.error as err:  # pragma: no cover - the bounds checks above come first
        raise MalformedError(str(err)) from err
    return Found(
        np.frombuffer(chans, np.uint16).copy(),
        np.frombuffer(times, np.uint64).astype(np.int64),
        np.frombuffer(offs, np.int64).copy(),
        np.frombuffer(lens, np.int64).copy(),
    )


def index_entries(buf: Buf, start: int, end: int) -> np.ndarray:
    """A message index's entries as a ``(n, 2)`` uint64 array of (log time, offset)."""
    return np.frombuffer(buf[start:end], dtype="<u8").reshape(-1, 2)


def from_indexes(
    data: bytes,
    entries: Mapping[int, np.ndarray],
    *,
    complete: bool,
    on_record: OnRecord | None,
) -> Found | None:
    """The messages that ``entries`` (channel id -> index entries) point to, checked; or None.

    Each entry must point at a message record of its channel and log time that lies inside the
    chunk. With ``complete=False`` the indexes are also proved to cover every message: the bytes
    between the indexed records are walked (they normally hold only schema and channel records,
    which are passed to ``on_record``) and any message found there is added. None means the indexes
    disagree with the chunk and the caller should walk it instead.
    """
    size = len(data)
    parts = [e for e in entries.values() if len(e)]
    if not parts:
        return Found.empty() if complete else None
    channel = np.concatenate(
        [np.full(len(e), cid, np.uint16) for cid, e in entries.items() if len(e)]
    )
    both = np.concatenate(parts) if len(parts) > 1 else parts[0]
    log_time = both[:, 0]
    offset = both[:, 1].astype(np.int64)
    if offset.min() < 0 or int(offset.max()) + _PREFIX > size:
        return None
    buf = np.frombuffer(data, np.uint8)
    rows = np.ndarray((size - _PREFIX + 1, _PREFIX), np.uint8, buf, 0, (1, 1))[offset]
    rec = rows.view(_MESSAGE_DTYPE).reshape(-1)
    length = rec["len"].astype(np.int64)
    ends = offset + 9 + length
    if not (
        np.all(rec["op"] == OP_MESSAGE)
        and np.all(rec["len"] >= 22)
        and np.all(rec["len"] < size)
        and int(ends.max()) <= size
        and np.array_equal(rec["ch"], channel)
        and np.array_equal(rec["lt"], log_time)
    ):
        return None
    found = Found(channel, log_time.astype(np.int64), offset + _PREFIX, length - 22)
    if complete:
        return found
    order = np.argsort(offset, kind="stable")
    starts, stops = offset[order], ends[order]
    if np.any(stops[:-1] > starts[1:]):
        return None
    gap_start = np.concatenate([[0], stops])
    gap_stop = np.concatenate([starts, [size]])
    extra = [found]
    try:
        for a, b in zip(gap_start.tolist(), gap_stop.tolist(), strict=True):
            if a < b:
                extra.append(walk(data, a, b, on_record))
    except MalformedError:
        return None
    return Found.concat(extra)
