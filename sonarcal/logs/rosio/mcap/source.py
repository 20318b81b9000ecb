"""One MCAP file as a :class:`~sonarcal.logs.rosio._source.Source`: what it holds, and its messages.

Read through the chunk index when :class:`~sonarcal.logs.rosio.mcap.layout.McapLayout` found the
file intact: chunks in order of their first log time, and only the chunks that hold a wanted channel
are decompressed. Otherwise the blocks the linear scan found, in file order. Each chunk is
decompressed and checked (size, CRC when set) on its own; one that fails is skipped and counted.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from .._source import Advance, SchemaText, TopicInfo, Window, merge_topic_info
from .chunks import ChunkError, Found, from_indexes, index_entries, inflate, walk
from .layout import McapLayout
from .records import (
    OP_MESSAGE_INDEX,
    Block,
    ChunkRef,
    MalformedError,
    RunRef,
    read_message_index,
    record_header,
)

WINDOW_CAP = 128 * 2**20  # bytes of decompressed chunks merged into one window at most


class McapSource(McapLayout):
    """One MCAP file as a log source: what it holds, and its messages in windows."""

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
        self.release_before(block.record_offset)  # blocks are read in file order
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
