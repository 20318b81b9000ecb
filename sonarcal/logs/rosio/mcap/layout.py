"""Where things are in one MCAP file: found from its summary when intact, else by a linear scan.

An intact file (valid footer, summary whose CRC holds, chunk indexes that agree with every chunk
header and account for every message the statistics count) is described by its summary. Anything
else is scanned: record headers only (chunk bodies are skipped by their length), which finds every
complete chunk before a cut and the top-level messages of unchunked files, and says what was lost.
"""

from __future__ import annotations

import mmap
import zlib
from pathlib import Path

from mcap.records import (
    Channel,
    ChunkIndex,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)

from ....errors import LogError
from .._damage import DamageLog
from .chunks import MAX_CHUNK, ChunkError
from .records import (
    FOOTER_SIZE,
    KIND,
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
    ChunkRef,
    MalformedError,
    RunRef,
    chunk_ref,
    parse,
    read_chunk_header,
    record_header,
)

RUN_CAP = 4 * 2**20  # bytes of top-level messages read as one block


class McapLayout:
    """An MCAP file with profile ``ros2``, opened and mapped; raises LogError if it is not one."""

    distro_hint: str | None = None

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size_bytes = path.stat().st_size
        self.damage = DamageLog(path.name)
        if self.size_bytes == 0:
            raise LogError(f"{path} is empty (0 bytes): not an MCAP log")
        with path.open("rb") as f:
            self._mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        self._released = 0  # pages before this byte were released (see release_before)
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
            profile = parse(Header, mm, body, end).profile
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
                "read by scanning the data section"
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
            footer_record = parse(Footer, mm, body, end)
            summary_start, crc = footer_record.summary_start, footer_record.summary_crc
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
                    self._release(data_start, summary_start)  # a page per chunk, and its neighbours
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
                self._register(parse(Schema, mm, body, end))
            elif opcode == OP_CHANNEL:
                self._register(parse(Channel, mm, body, end))
            elif opcode == OP_STATISTICS:
                self.statistics = parse(Statistics, mm, body, end)
            elif opcode == OP_CHUNK_INDEX:
                chunks.append(chunk_ref(parse(ChunkIndex, mm, body, end)))
            elif opcode == OP_METADATA_INDEX:
                where = parse(MetadataIndex, mm, body, end)
                op2, b2, e2 = record_header(mm, where.offset, where.offset + where.length)
                if op2 == OP_METADATA:
                    metadata = parse(Metadata, mm, b2, e2)
                    self._metadata[metadata.name] = metadata.metadata
            pos = end
        return chunks

    def _scan_data(self, start: int, stop: int, *, from_summary: bool) -> str:
        """Find the blocks of the data section by reading record headers only; how it ended."""
        pos = start
        last_chunk: ChunkRef | None = None
        run: RunRef | None = None
        while pos < stop:
            try:
                opcode, body, end = record_header(self._mm, pos, stop)
                if opcode == 0:  # reserved in MCAP: zeros or garbage, not a record
                    raise MalformedError("opcode 0")
            except MalformedError:
                again = self._skip_unparsable(pos, stop)
                if again is None:
                    return "cut"
                last_chunk, run, pos = None, None, again
                continue
            if opcode == OP_CHUNK:
                run, last_chunk = None, self._scan_chunk(pos, body, end)
            elif opcode == OP_MESSAGE_INDEX:
                if last_chunk is not None and end - body >= 6:
                    channel_id = int.from_bytes(self._mm[body : body + 2], "little")
                    last_chunk.indexes[channel_id] = pos
                    last_chunk.index_end = end
            elif opcode == OP_MESSAGE and end - body >= 22:
                last_chunk, run = None, self._scan_message(run, pos, body, end)
            elif opcode in (OP_DATA_END, OP_FOOTER):
                return "data end"
            else:
                last_chunk = None
                if opcode in (OP_SCHEMA, OP_CHANNEL, OP_METADATA):
                    if opcode == OP_METADATA or not from_summary:
                        self._scan_definition(opcode, pos, body, end)
                else:
                    run = None
            pos = end
        return "end of file"

    def _skip_unparsable(self, pos: int, stop: int) -> int | None:
        """Where reading resumes after bytes at ``pos`` that do not parse (the loss noted), or
        None when nothing after them does (the file is cut there)."""
        again = self._resync(pos, stop)
        if again is None:
            self._cut_inside(pos, stop)
            return None
        self.damage.lose(
            f"bytes {pos:,}–{again:,} do not parse as records (a damaged record header?) "
            f"and were skipped; reading resumed at the chunk at byte {again:,}",
            key=pos, chunks=1, nbytes=again - pos, messages=None,
        )  # fmt: skip
        return again

    def _scan_chunk(self, pos: int, body: int, end: int) -> ChunkRef | None:
        """The chunk record at ``pos`` as a block (None, the loss noted, if its header is bad)."""
        try:
            chunk = read_chunk_header(self._mm, pos, body, end)
        except MalformedError:
            self.damage.lose(
                f"the chunk at byte {pos:,} has an unreadable header and was skipped",
                key=pos, chunks=1, nbytes=end - pos, messages=None,
            )  # fmt: skip
            return None
        chunk.index_end = end
        self.blocks.append(chunk)
        return chunk

    def _scan_message(self, run: RunRef | None, pos: int, body: int, end: int) -> RunRef:
        """The top-level message at ``pos`` added to ``run`` (a new run, a new block, after
        :data:`RUN_CAP` bytes or when there is none)."""
        log_time = int.from_bytes(self._mm[body + 6 : body + 14], "little")
        if run is None or run.record_end - run.record_offset > RUN_CAP:
            run = RunRef(pos, end, log_time, log_time, 0)
            self.blocks.append(run)
        run.record_end = end
        run.start_time = min(run.start_time, log_time)
        run.end_time = max(run.end_time, log_time)
        run.count += 1
        return run

    def _scan_definition(self, opcode: int, pos: int, body: int, end: int) -> None:
        """A schema, channel or metadata record of the data section, registered (a malformed
        schema or channel is a loss: its messages cannot be decoded; bad metadata is ignored)."""
        if opcode == OP_METADATA:
            try:
                metadata = parse(Metadata, self._mm, body, end)
            except MalformedError:
                return
            self._metadata[metadata.name] = metadata.metadata
            return
        kind_type: type[Schema | Channel] = Schema if opcode == OP_SCHEMA else Channel
        try:
            record = parse(kind_type, self._mm, body, end)
        except MalformedError as err:
            kind = "schema" if opcode == OP_SCHEMA else "channel"
            self.damage.lose(
                f"the {kind} record at byte {pos:,} is malformed ({err}) and was "
                f"skipped: the messages of its {kind} cannot be decoded",
                key=pos, chunks=0, nbytes=end - pos, messages=None,
            )  # fmt: skip
            return
        self._register(record)

    def _resync(self, pos: int, stop: int) -> int | None:
        """The next offset after ``pos`` where a whole, plausible chunk record starts, if any.

        Plausible: its header parses, names a known compression, its data fills the record exactly,
        and it ends at ``stop`` or where another record header parses.
        """
        mm = self._mm
        at = pos + 1
        while (at := mm.find(b"\x06", at, stop)) >= 0:
            try:
                _, body, end = record_header(mm, at, stop)
                ref = read_chunk_header(mm, at, body, end)
                if (
                    ref.compression in ("", "zstd", "lz4")
                    and ref.data_offset + ref.data_length == end
                    and ref.uncompressed_size <= MAX_CHUNK
                    and (end == stop or 0 < record_header(mm, end, stop)[0] <= OP_DATA_END)
                ):
                    return at
            except MalformedError:
                pass
            at += 1
        return None

    def _cut_inside(self, pos: int, stop: int) -> None:
        """The file ends (or turns to garbage) inside the record at ``pos``."""
        opcode = self._mm[pos] if pos < stop else -1
        size = self.size_bytes
        chunks, messages = 0, None  # what was lost with the bytes from pos on (None: unknown)
        if opcode == OP_CHUNK:
            chunks = 1
            sentence = (
                f"file ends at byte {size:,} inside a chunk (which starts at byte {pos:,}): "
                "the last 1 chunk(s) were lost"
            )
        elif opcode == OP_MESSAGE:
            channel = None
            if pos + 11 <= stop:
                channel = self.channels.get(int.from_bytes(self._mm[pos + 9 : pos + 11], "little"))
            messages = {channel.topic if channel else "(unknown topic)": 1}
            sentence = f"file ends at byte {size:,} inside a message record: 1 message was lost"
        elif opcode == OP_DATA_END:  # written after the last chunk: nothing after it is data
            self.damage.note(
                f"file ends at byte {size:,} inside its data end record, after its last "
                "complete chunk: read by scanning, nothing lost"
            )
            return
        elif 0 < opcode < OP_DATA_END:  # before the data end: the recording went on
            sentence = (
                f"file ends at byte {size:,} inside the {KIND[opcode]} record at byte {pos:,} "
                "before the end of its data: whatever the recording held after it was lost"
            )
        elif not any(self._mm[pos:stop]):
            sentence = (
                f"the last {stop - pos:,} bytes (from byte {pos:,}) are zeros: the end of the "
                "recording never reached the disk"
            )
        else:
            sentence = (
                f"unreadable record at byte {pos:,} (opcode {opcode:#04x}): the remaining "
                f"{stop - pos:,} bytes were not read"
            )
        self.damage.lose(sentence, key=pos, chunks=chunks, nbytes=stop - pos, messages=messages)

    def _register(self, record: Schema | Channel) -> None:
        if isinstance(record, Schema):
            self.schemas.setdefault(record.id, record)
        else:
            self.channels.setdefault(record.id, record)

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

    def release_before(self, offset: int) -> None:
        """Drop the mapped pages before byte ``offset`` from this process's memory: what a
        stream has read no longer counts in its resident size (the OS keeps it cached)."""
        self._release(self._released, offset)
        self._released = max(self._released, offset - offset % mmap.PAGESIZE)

    def _release(self, start: int, stop: int) -> None:
        start -= start % mmap.PAGESIZE
        stop -= stop % mmap.PAGESIZE
        if stop > start and hasattr(mmap, "MADV_DONTNEED"):
            self._mm.madvise(mmap.MADV_DONTNEED, start, stop - start)

    def close(self) -> None:
        mm = getattr(self, "_mm", None)
        if mm is not None and not mm.closed:
            mm.close()
