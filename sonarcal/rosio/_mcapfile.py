"""One MCAP file as a :class:`~sonarcal.rosio._source.Source`, intact or damaged.

An intact file (valid footer, summary whose CRC holds, chunk indexes that account for every message
the statistics count) is read through its chunk index, chunks in order of their first log time, and
only the chunks that hold a wanted channel are decompressed. Anything else is read by a linear scan
of the data section: record headers only (chunk bodies are skipped by their length), which finds
every complete chunk before a cut and the top-level messages of unchunked files. Each chunk is
decompressed and checked (size, CRC when set) on its own; one that fails is skipped and counted.
"""

from __future__ import annotations

import mmap
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import LogError
from ._chunks import ChunkError, Found, from_indexes, index_entries, inflate, walk
from ._damage import DamageLog
from ._records import (
    FOOTER_SIZE,
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    Block,
    Channel,
    ChunkRef,
    MalformedError,
    RunRef,
    Schema,
    Statistics,
    read_channel,
    read_chunk_header,
    read_chunk_index,
    read_footer,
    read_header,
    read_message_index,
    read_metadata,
    read_metadata_index,
    read_schema,
    read_statistics,
    record_header,
)
from ._source import Advance, SchemaText, TopicInfo, Window, merge_topic_info

WINDOW_CAP = 128 * 2**20  # bytes of decompressed chunks merged into one window at most
RUN_CAP = 4 * 2**20  # bytes of top-level messages read as one block


class McapSource:
    """An MCAP file with profile ``ros2``; raises LogError if it is not one."""

    distro_hint: str | None = None

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size_bytes = path.stat().st_size
        self.damage = DamageLog(path.name)
        if self.size_bytes == 0:
            raise LogError(f"{path} is empty (0 bytes): not an MCAP log")
        with path.open("rb") as f:
            self._mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.statistics: Statistics | None = None
        self.blocks: list[Block] = []
        self.indexed = False  # blocks come from a trustworthy chunk index
        self._summary_ok = False
        self._metadata: dict[str, dict[str, str]] = {}
        self._scan: tuple[dict[int, int], tuple[int, int] | None] | None = None
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    # --- opening -------------------------------------------------------------------------------

    def _open(self) -> None:
        mm, size = self._mm, self.size_bytes
        head = mm[: min(size, len(MAGIC))]
        if head != MAGIC[: len(head)]:
            raise LogError(
                f"{self.path} is not an MCAP file (it does not start with the MCAP magic)"
            )
        if size < len(MAGIC):
            self._cut_before_data(size)
            return
        try:
            opcode, body, end = record_header(mm, len(MAGIC), size)
            if opcode != OP_HEADER:
                raise LogError(f"{self.path} is not a valid MCAP file (no header record)")
            profile, _library = read_header(mm, body, end)
        except MalformedError:
            self._cut_before_data(size)
            return
        if profile != "ros2":
            raise LogError(
                f"{self.path} is an MCAP file of profile {profile!r}, not 'ros2': "
                "sonarcal reads ROS 2 logs only"
            )
        data_start = end
        summary_start, problem = self._read_summary(data_start)
        if summary_start is not None and self.indexed:
            return
        if summary_start is not None:
            self._scan_data(data_start, summary_start, from_summary=True)
            return
        ended = self._scan_data(data_start, size, from_summary=False)
        if problem:
            self.damage.note(f"{problem}: read by scanning the data section instead")
        elif ended == "data end":
            self.damage.note(
                f"its summary or footer is missing or damaged (the file ends at byte {size:,}): "
                "read by scanning the data section, no data lost"
            )
        elif ended == "end of file":
            self.damage.note(
                f"file ends at byte {size:,} after its last complete record, without a summary "
                "(the recording did not finish): read by scanning the data section"
            )

    def _cut_before_data(self, size: int) -> None:
        self.damage.lose(
            f"its MCAP header is cut off or damaged (the file has {size:,} bytes): no data read",
            key="header",
            chunks=0,
            nbytes=size,
            messages=None,
        )

    def _read_summary(self, data_start: int) -> tuple[int | None, str]:
        """Read footer and summary: (end of the data section, "") if valid, else (None, problem)."""
        mm, size = self._mm, self.size_bytes
        footer = size - len(MAGIC) - FOOTER_SIZE
        if footer < data_start or mm[size - len(MAGIC) :] != MAGIC:
            return None, ""
        try:
            opcode, body, end = record_header(mm, footer, size - len(MAGIC))
            if opcode != OP_FOOTER or end != size - len(MAGIC):
                return None, "its footer is damaged"
            summary_start, _offsets, crc = read_footer(mm, body, end)
        except MalformedError:
            return None, "its footer is damaged"
        if summary_start == 0:
            return footer, ""  # a valid file without a summary: scan it
        if not data_start <= summary_start <= footer:
            return None, "its footer points outside the file"
        if crc and zlib.crc32(mm[summary_start : footer + 25]) != crc:
            return None, "its summary failed its CRC check"
        try:
            chunks = self._parse_summary(summary_start, footer)
        except MalformedError as err:
            self.schemas.clear()
            self.channels.clear()
            self.statistics = None
            self._metadata.clear()
            return None, f"its summary does not parse ({err})"
        self._summary_ok = True
        stats = self.statistics
        if chunks and stats is not None:
            indexed = sum((c.index_end - c.record_end - 15 * len(c.indexes)) // 16 for c in chunks)
            if (
                indexed == stats.message_count
                and all(c.index_end - c.record_end >= 15 * len(c.indexes) for c in chunks)
                and all(cid in self.channels for c in chunks for cid in c.indexes)
            ):
                try:
                    for chunk in chunks:
                        self._check_header(chunk)
                except ChunkError:
                    self.damage.note(
                        "its summary's chunk index disagrees with the chunks: read by scanning "
                        "the data section instead"
                    )
                else:
                    self.indexed = True
                    self.blocks = sorted(chunks, key=lambda c: (c.start_time, c.record_offset))
        return summary_start, ""

    def _parse_summary(self, start: int, stop: int) -> list[ChunkRef]:
        mm = self._mm
        chunks: list[ChunkRef] = []
        pos = start
        while pos < stop:
            opcode, body, end = record_header(mm, pos, stop)
            if opcode == OP_SCHEMA:
                self._register(read_schema(mm, body, end))
            elif opcode == OP_CHANNEL:
                self._register(read_channel(mm, body, end))
            elif opcode == OP_STATISTICS:
                self.statistics = read_statistics(mm, body, end)
            elif opcode == OP_CHUNK_INDEX:
                chunks.append(read_chunk_index(mm, body, end))
            elif opcode == OP_METADATA_INDEX:
                offset, length = read_metadata_index(mm, body, end)
                op2, b2, e2 = record_header(mm, offset, offset + length)
                if op2 == OP_METADATA:
                    name, values = read_metadata(mm, b2, e2)
                    self._metadata[name] = values
            pos = end
        return chunks

    def _scan_data(self, start: int, stop: int, *, from_summary: bool) -> str:
        """Find the blocks of the data section by reading record headers only; how it ended."""
        mm = self._mm
        pos = start
        last_chunk: ChunkRef | None = None
        run: RunRef | None = None
        while pos < stop:
            try:
                opcode, body, end = record_header(mm, pos, stop)
            except MalformedError:
                self._cut_inside(pos, stop)
                return "cut"
            if opcode == OP_CHUNK:
                run = None
                try:
                    last_chunk = read_chunk_header(mm, pos, body, end)
                except MalformedError:
                    last_chunk = None
                    self.damage.lose(
                        f"the chunk at byte {pos:,} has an unreadable header and was skipped",
                        key=pos,
                        chunks=1,
                        nbytes=end - pos,
                        messages=None,
                    )
                else:
                    last_chunk.index_end = end
                    self.blocks.append(last_chunk)
            elif opcode == OP_MESSAGE_INDEX:
                if last_chunk is not None and end - body >= 6:
                    channel_id = int.from_bytes(mm[body : body + 2], "little")
                    last_chunk.indexes[channel_id] = pos
                    last_chunk.index_end = end
            elif opcode == OP_MESSAGE and end - body >= 22:
                last_chunk = None
                log_time = int.from_bytes(mm[body + 6 : body + 14], "little")
                if run is None or run.record_end - run.record_offset > RUN_CAP:
                    run = RunRef(pos, end, log_time, log_time, 0)
                    self.blocks.append(run)
                run.record_end = end
                run.start_time = min(run.start_time, log_time)
                run.end_time = max(run.end_time, log_time)
                run.count += 1
            else:
                last_chunk = None
                if opcode in (OP_SCHEMA, OP_CHANNEL) and not from_summary:
                    try:
                        record = (read_schema if opcode == OP_SCHEMA else read_channel)(
                            mm, body, end
                        )
                    except MalformedError:
                        pass
                    else:
                        self._register(record)
                elif opcode == OP_METADATA:
                    try:
                        name, values = read_metadata(mm, body, end)
                        self._metadata[name] = values
                    except MalformedError:
                        pass
                elif opcode in (OP_DATA_END, OP_FOOTER):
                    return "data end"
                if opcode not in (OP_SCHEMA, OP_CHANNEL, OP_METADATA):
                    run = None
            pos = end
        return "end of file"

    def _cut_inside(self, pos: int, stop: int) -> None:
        """The file ends (or turns to garbage) inside the record at ``pos``."""
        opcode = self._mm[pos] if pos < stop else -1
        size = self.size_bytes
        if opcode == OP_CHUNK:
            self.damage.lose(
                f"file ends at byte {size:,} inside a chunk (which starts at byte {pos:,}): "
                "the last 1 chunk(s) were lost",
                key=pos,
                chunks=1,
                nbytes=stop - pos,
                messages=None,
            )
        elif opcode == OP_MESSAGE:
            channel = None
            if pos + 11 <= stop:
                channel = self.channels.get(int.from_bytes(self._mm[pos + 9 : pos + 11], "little"))
            self.damage.lose(
                f"file ends at byte {size:,} inside a message record: 1 message was lost",
                key=pos,
                chunks=0,
                nbytes=stop - pos,
                messages={channel.topic if channel else "(unknown topic)": 1},
            )
        elif 0 < opcode <= OP_DATA_END:
            self.damage.note(
                f"file ends at byte {size:,} inside an index or summary record, after its last "
                "complete chunk: read by scanning, nothing lost"
            )
        else:
            self.damage.lose(
                f"unreadable record at byte {pos:,} (opcode {opcode:#04x}): the remaining "
                f"{stop - pos:,} bytes were not read",
                key=pos,
                chunks=0,
                nbytes=stop - pos,
                messages=None,
            )

    def _register(self, record: Schema | Channel) -> None:
        if isinstance(record, Schema):
            self.schemas.setdefault(record.id, record)
        else:
            self.channels.setdefault(record.id, record)

    # --- what the file holds -------------------------------------------------------------------

    def _summary_describes(self) -> bool:
        """True if the summary names every channel it counts (else topics need a scan)."""
        stats = self.statistics
        if not self._summary_ok or stats is None:
            return False
        return all(cid in self.channels for cid in stats.channel_message_counts)

    def _full_scan(self) -> tuple[dict[int, int], tuple[int, int] | None]:
        """Counts per channel and time range of every message in a complete chunk (cached)."""
        if self._scan is None:
            counts: dict[int, int] = {}
            lo, hi = None, None
            for block in self.blocks:
                got = self._decode(block, None)
                if got is None:
                    continue
                found = got[1]
                if len(found.log_time):
                    ids, n = np.unique(found.channel, return_counts=True)
                    for cid, k in zip(ids.tolist(), n.tolist(), strict=True):
                        counts[cid] = counts.get(cid, 0) + k
                    a, b = int(found.log_time.min()), int(found.log_time.max())
                    lo = a if lo is None else min(lo, a)
                    hi = b if hi is None else max(hi, b)
            self._scan = (counts, None if lo is None or hi is None else (lo, hi))
        return self._scan

    def topics(self) -> dict[str, TopicInfo]:
        if self._summary_describes():
            stats = self.statistics
            counts: dict[int, int] | None = stats.channel_message_counts if stats else None
        else:
            counts = self._full_scan()[0]
        out: dict[str, TopicInfo] = {}
        for cid, channel in sorted(self.channels.items()):
            schema = self.schemas.get(channel.schema_id)
            info = TopicInfo(
                channel.topic,
                schema.name if schema else "",
                None if counts is None else counts.get(cid, 0),
                schema.encoding if schema else "",
                channel.message_encoding,
            )
            have = out.get(channel.topic)
            out[channel.topic] = info if have is None else merge_topic_info(have, info)
        return out

    def time_range(self) -> tuple[int, int] | None:
        stats = self.statistics
        if self._summary_describes() and stats is not None:
            if stats.message_count == 0:
                return None
            return stats.message_start_time, stats.message_end_time
        return self._full_scan()[1]

    def schema(self, topic: str) -> SchemaText | None:
        if not self._summary_describes():
            self._full_scan()
        for channel in self.channels.values():
            if channel.topic == topic:
                schema = self.schemas.get(channel.schema_id)
                if schema is not None:
                    return SchemaText(schema.name, schema.encoding, schema.data)
        return None

    def metadata(self) -> dict[str, dict[str, str]]:
        return dict(self._metadata)

    def first_payload(self, topic: str) -> bytes | None:
        for window in self.windows(frozenset([topic]), lambda _n: None):
            log_time, offset, length = window.topics[topic]
            i = int(np.argmin(log_time))
            o, n = int(offset[i]), int(length[i])
            return window.buffer[o : o + n].tobytes()
        return None

    # --- reading -------------------------------------------------------------------------------

    def _ids(self, topics: frozenset[str]) -> frozenset[int]:
        return frozenset(cid for cid, ch in self.channels.items() if ch.topic in topics)

    def _skippable(self, block: Block, wanted: frozenset[int]) -> bool:
        if not isinstance(block, ChunkRef) or (not block.indexes and not self.indexed):
            return False
        ids = block.indexes.keys()
        if not self.indexed and not all(cid in self.channels for cid in ids):
            return False  # a channel defined inside this chunk: read it to learn its topic
        return wanted.isdisjoint(ids)

    def windows(self, topics: frozenset[str], advance: Advance) -> Iterator[Window]:
        """Windows of wanted messages: consecutive blocks whose wanted log times overlap merge.

        Read through the index, a window closes only when the next chunk starts (all channels) at
        or after its last message, so no later window holds an older message.
        """
        pending: list[tuple[bytes, Found]] = []
        pending_bytes, pending_end = 0, 0
        for block in self.blocks:
            wanted = self._ids(topics)
            if self._skippable(block, wanted):
                advance(block.bytes_in_file)
                continue
            got = self._decode(block, wanted if self.indexed else None)
            advance(block.bytes_in_file)
            if got is None:
                continue
            data, found = got
            found = found.select(self._ids(topics))
            if not len(found.log_time):
                continue
            lo, hi = int(found.log_time.min()), int(found.log_time.max())
            if self.indexed:  # chunks in order of start time: no later message is older than this
                lo = min(lo, block.start_time)
            if pending and (lo >= pending_end or pending_bytes >= WINDOW_CAP):
                yield self._window(pending)
                pending, pending_bytes, pending_end = [], 0, 0
            pending.append((data, found))
            pending_bytes += len(data)
            pending_end = max(pending_end, hi)
        if pending:
            yield self._window(pending)

    def _window(self, parts: list[tuple[bytes, Found]]) -> Window:
        if len(parts) == 1:
            buffer = np.frombuffer(parts[0][0], np.uint8)
            found = parts[0][1]
        else:
            buffer = np.concatenate([np.frombuffer(d, np.uint8) for d, _ in parts])
            shift = np.cumsum([0] + [len(d) for d, _ in parts[:-1]])
            found = Found.concat(
                [
                    Found(f.channel, f.log_time, f.offset + s, f.length)
                    for (_, f), s in zip(parts, shift.tolist(), strict=True)
                ]
            )
        by_topic: dict[str, list[int]] = {}
        for cid in np.unique(found.channel).tolist():
            by_topic.setdefault(self.channels[cid].topic, []).append(cid)
        out = {}
        for topic, ids in by_topic.items():
            f = found.select(frozenset(ids))
            out[topic] = (f.log_time, f.offset, f.length)
        return Window(buffer, out)

    def _decode(self, block: Block, wanted: frozenset[int] | None) -> tuple[bytes, Found] | None:
        """The block's records and messages (all channels, or ``wanted`` ones); None if lost."""
        mm = self._mm
        if isinstance(block, RunRef):
            data = mm[block.record_offset : block.record_end]
            try:
                return data, walk(data, 0, len(data), self._register)
            except MalformedError as err:
                self.damage.lose(
                    f"messages at bytes {block.record_offset:,}–{block.record_end:,} do not parse "
                    f"({err}) and were skipped",
                    key=block.record_offset,
                    chunks=0,
                    nbytes=block.bytes_in_file,
                    messages=None,
                )
                return None
        try:
            raw = mm[block.data_offset : block.data_offset + block.data_length]
            data = inflate(raw, block)
            entries = self._entries(block, wanted)
            found = None
            if entries is not None:
                found = from_indexes(data, entries, complete=self.indexed, on_record=self._register)
            if found is None:
                try:
                    found = walk(data, 0, len(data), self._register)
                except MalformedError as err:
                    raise ChunkError(f"holds records that do not parse ({err})") from err
        except ChunkError as err:
            self.damage.lose(
                f"the chunk at byte {block.record_offset:,} {err} and was skipped"
                + self._lost_words(block),
                key=block.record_offset,
                chunks=1,
                nbytes=block.bytes_in_file,
                messages=self._lost_counts(block),
            )
            return None
        if not self.indexed:
            self._orphans(block, found)
        return data, found

    def _orphans(self, block: Block, found: Found) -> None:
        """Count messages whose channel is defined nowhere readable (its chunk was lost)."""
        ids, counts = np.unique(found.channel, return_counts=True)
        unknown = {
            f"(channel {cid})": n
            for cid, n in zip(ids.tolist(), counts.tolist(), strict=True)
            if cid not in self.channels
        }
        if unknown:
            self.damage.orphan(unknown, key=(block.record_offset, "orphans"))

    def _check_header(self, block: ChunkRef) -> None:
        """Check an index entry against the chunk record it points to; take the chunk's CRC."""
        try:
            opcode, body, end = record_header(self._mm, block.record_offset, self.size_bytes)
            if opcode != OP_CHUNK or end != block.record_end:
                raise MalformedError("not a chunk record")
            own = read_chunk_header(self._mm, block.record_offset, body, end)
        except MalformedError as err:
            raise ChunkError("is not where the summary's chunk index says") from err
        if (own.compression, own.data_offset, own.data_length, own.uncompressed_size) != (
            block.compression,
            block.data_offset,
            block.data_length,
            block.uncompressed_size,
        ):
            raise ChunkError("has a header that disagrees with the summary's chunk index")
        block.crc = own.crc

    def _entries(
        self, block: ChunkRef, wanted: frozenset[int] | None
    ) -> dict[int, np.ndarray] | None:
        """Index entries of the block's channels (``wanted`` ones if given); None if unusable."""
        if not block.indexes:
            return None
        out = {}
        for cid, offset in block.indexes.items():
            if wanted is not None and cid not in wanted:
                continue
            try:
                opcode, body, end = record_header(self._mm, offset, self.size_bytes)
                channel_id, a, b = read_message_index(self._mm, body, end)
            except MalformedError:
                return None
            if opcode != OP_MESSAGE_INDEX or channel_id != cid:
                return None
            out[cid] = index_entries(self._mm, a, b)
        return out

    def _lost_counts(self, block: ChunkRef) -> dict[str, int] | None:
        entries = self._entries(block, None)
        if entries is None or (not self.indexed and not block.indexes):
            return None
        counts: dict[str, int] = {}
        for cid, e in entries.items():
            channel = self.channels.get(cid)
            topic = channel.topic if channel else f"channel {cid}"
            counts[topic] = counts.get(topic, 0) + len(e)
        return counts

    def _lost_words(self, block: ChunkRef) -> str:
        counts = self._lost_counts(block)
        if counts is None:
            return " (how many messages it held is unknown)"
        return f" ({sum(counts.values()):,} messages lost)"

    def close(self) -> None:
        mm = getattr(self, "_mm", None)
        if mm is not None and not mm.closed:
            mm.close()
