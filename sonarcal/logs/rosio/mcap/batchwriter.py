"""A batch MCAP writer: whole batches of messages become chunk records with numpy.

``mcap.writer.Writer.add_message`` costs ~10 µs per message in Python, three quarters of what
``sonarcal simulate`` spent. Here a batch's 31-byte message record headers are one numpy
structured array and the records one ``bytes.join``; message indexes are offsets computed with
``cumsum`` and written as one array each. Every other record is the ``mcap`` library's own
(``mcap.records``, encoded by its ``RecordBuilder``). The file is a standard MCAP (spec version
0): header; schemas, channels and metadata in the data section; zstd chunks each followed by its
message indexes; data end with the data CRC; a summary with schemas, channels, statistics,
metadata and chunk indexes, summary offsets and the footer with the summary CRC. Tests read it
back with ``mcap``, rosbags and sonarcal.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence
from typing import IO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from numpy.typing import NDArray

from .records import MAGIC, OP_FOOTER, OP_MESSAGE, OP_MESSAGE_INDEX

_MESSAGE_RECORD = np.dtype(
    [
        ("op", "u1"),
        ("length", "<u8"),
        ("channel", "<u2"),
        ("sequence", "<u4"),
        ("log", "<u8"),
        ("pub", "<u8"),
    ]
)
_MESSAGE_OVERHEAD = _MESSAGE_RECORD.itemsize - 9  # body bytes before the data


def _encoded(record: McapRecord) -> bytes:
    """One record's bytes, as the mcap library writes it."""
    builder = RecordBuilder()
    record.write(builder)
    return bytes(builder.end())


def _sorted(items: Mapping[str, str]) -> dict[str, str]:
    """A string map in key order (the files do not depend on the caller's dict order)."""
    return dict(sorted(items.items()))


class BatchMcapWriter:
    """Writes an MCAP file to ``stream`` (not closed by :meth:`finish`)."""

    def __init__(self, stream: IO[bytes], *, chunk_size: int = 1 << 20, level: int = 3):
        self._stream = stream
        self._chunk_size = chunk_size
        self._compressor = zstandard.ZstdCompressor(level=level)
        self._position = 0
        self._crc = 0  # of the data section, then of the summary
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._channel_ids: list[int] = []
        self._sequence: dict[int, int] = {}
        self._metadata: list[MetadataIndex] = []
        self._chunks: list[ChunkIndex] = []
        self._counts: dict[int, int] = {}
        self._time_range: tuple[int, int] | None = None
        self._pending: list[bytes] = []
        self._pending_size = 0
        self._pending_index: list[
            tuple[NDArray[np.uint16], NDArray[np.uint64], NDArray[np.uint64]]
        ] = []
        self._pending_times: tuple[int, int] | None = None

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._position += len(data)

    def start(self, profile: str, library: str) -> None:
        self._write(MAGIC + _encoded(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        record = _encoded(Schema(id=schema_id, data=data, encoding=encoding, name=name))
        self._schemas.append(record)
        self._write(record)
        return schema_id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str]
    ) -> int:
        channel_id = len(self._channels) + 1
        record = _encoded(
            Channel(
                id=channel_id,
                topic=topic,
                message_encoding=message_encoding,
                metadata=_sorted(metadata),
                schema_id=schema_id,
            )
        )
        self._channels.append(record)
        self._channel_ids.append(channel_id)
        self._sequence[channel_id] = 0
        self._counts[channel_id] = 0
        self._write(record)
        return channel_id

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self.flush()  # keep chunks and metadata apart, in order
        record = _encoded(Metadata(name=name, metadata=_sorted(data)))
        self._metadata.append(MetadataIndex(offset=self._position, length=len(record), name=name))
        self._write(record)

    def add_messages(
        self,
        channel_ids: NDArray[np.int64],
        log_times: NDArray[np.int64],
        payloads: Sequence[bytes],
    ) -> None:
        """Messages in the order given; ``log_times`` ns double as publish times."""
        k = len(payloads)
        if k == 0:
            return
        channels = np.asarray(channel_ids, dtype=np.uint16)
        times = np.asarray(log_times, dtype=np.uint64)
        lengths = np.fromiter(map(len, payloads), dtype=np.uint64, count=k)
        headers = np.empty(k, dtype=_MESSAGE_RECORD)
        headers["op"] = OP_MESSAGE
        headers["length"] = lengths + _MESSAGE_OVERHEAD
        headers["channel"] = channels
        sequence = np.empty(k, dtype=np.uint32)
        for channel in np.unique(channels).tolist():
            mine = channels == channel
            start = self._sequence[channel]
            count = int(np.count_nonzero(mine))
            sequence[mine] = np.arange(start + 1, start + count + 1, dtype=np.uint32)
            self._sequence[channel] = start + count
            self._counts[channel] += count
        headers["sequence"] = sequence
        headers["log"] = times
        headers["pub"] = times
        size = _MESSAGE_RECORD.itemsize
        flat = headers.tobytes()
        parts = [b""] * (2 * k)
        parts[0::2] = [flat[i : i + size] for i in range(0, k * size, size)]
        parts[1::2] = payloads
        offsets = self._pending_size + np.concatenate(([0], np.cumsum(lengths + size)[:-1]))
        self._pending.append(b"".join(parts))
        self._pending_size += int(lengths.sum()) + k * size
        self._pending_index.append((channels, times, offsets.astype(np.uint64)))
        lo, hi = int(times.min()), int(times.max())
        old = self._pending_times
        self._pending_times = (lo, hi) if old is None else (min(old[0], lo), max(old[1], hi))
        if self._pending_size >= self._chunk_size:
            self.flush()

    def flush(self) -> None:
        """Write the messages added so far as one chunk (nothing if there are none)."""
        if not self._pending or self._pending_times is None:
            return
        records = b"".join(self._pending)
        compressed = self._compressor.compress(records)
        start, end = self._pending_times
        chunk_offset = self._position
        self._write(
            _encoded(
                Chunk(
                    compression="zstd",
                    data=compressed,
                    message_end_time=end,
                    message_start_time=start,
                    uncompressed_crc=zlib.crc32(records),
                    uncompressed_size=len(records),
                )
            )
        )
        chunk_length = self._position - chunk_offset
        channels = np.concatenate([c for c, _, _ in self._pending_index])
        times = np.concatenate([t for _, t, _ in self._pending_index])
        offsets = np.concatenate([o for _, _, o in self._pending_index])
        index_offsets: dict[int, int] = {}
        index_start = self._position
        for channel in np.unique(channels).tolist():
            mine = channels == channel
            order = np.argsort(times[mine], kind="stable")
            pairs = np.column_stack([times[mine][order], offsets[mine][order]]).astype("<u8")
            entries = pairs.tobytes()
            index_offsets[channel] = self._position
            head = struct.pack("<BQHI", OP_MESSAGE_INDEX, 6 + len(entries), channel, len(entries))
            self._write(head + entries)
        self._chunks.append(
            ChunkIndex(
                chunk_length=chunk_length,
                chunk_start_offset=chunk_offset,
                compression="zstd",
                compressed_size=len(compressed),
                message_end_time=end,
                message_index_length=self._position - index_start,
                message_index_offsets=dict(sorted(index_offsets.items())),
                message_start_time=start,
                uncompressed_size=len(records),
            )
        )
        old = self._time_range
        self._time_range = (start, end) if old is None else (min(old[0], start), max(old[1], end))
        self._pending, self._pending_size, self._pending_index = [], 0, []
        self._pending_times = None
        self._stream.flush()

    def finish(self) -> None:
        """Write the last chunk, the summary and the footer."""
        self.flush()
        self._write(_encoded(DataEnd(data_section_crc=self._crc)))
        self._crc = 0  # from here the running CRC is the summary's
        summary_start = self._position
        groups: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list[bytes]) -> None:
            if records:
                start = self._position
                for record in records:
                    self._write(record)
                groups.append(SummaryOffset(opcode, start, self._position - start))

        start, end = self._time_range or (0, 0)
        statistics = Statistics(
            attachment_count=0,
            channel_count=len(self._channels),
            channel_message_counts=dict(sorted(self._counts.items())),
            chunk_count=len(self._chunks),
            message_count=sum(self._counts.values()),
            message_end_time=end,
            message_start_time=start,
            metadata_count=len(self._metadata),
            schema_count=len(self._schemas),
        )
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [_encoded(statistics)])
        group(Opcode.METADATA_INDEX, [_encoded(m) for m in self._metadata])
        group(Opcode.CHUNK_INDEX, [_encoded(c) for c in self._chunks])
        summary_offset_start = self._position
        for offset in groups:
            self._write(_encoded(offset))
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, self._crc)
        self._stream.write(footer_head + struct.pack("<I", crc) + MAGIC)
        self._stream.flush()
