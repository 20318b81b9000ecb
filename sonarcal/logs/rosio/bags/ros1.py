"""A ROS 1 bag (format 2.0: uncompressed, bz2 or lz4 chunks) as a log ``Source``.

An intact bag's topics, counts and time range come from its index through rosbags' ``rosbag1``
``Reader``. Messages are read chunk by chunk with rosbags' record parsing (``Header``, its
decompressors) and converted to CDR with rosbags' serialisers under the definitions stored in
the bag's own connection records (custom types included), so the rest of sonarcal decodes them as
it decodes a ROS 2 log. A bag without a usable index (a recording that was killed) is scanned
instead: every complete chunk is read and what the file lost at its end is reported as damage.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from rosbags.rosbag1 import Reader, ReaderError
from rosbags.rosbag1.reader import Header, RecordType, decompressors, read_uint32
from rosbags.typesys import TypesysError

from ....errors import LogError
from .._damage import DamageLog
from .._source import Advance, SchemaText, TopicInfo, Window
from ..cdr.schemas import DECODE_ERRORS, typestore_from_schema

MAGIC = b"#ROSBAG V2.0\n"
BATCH = 20_000  # messages per window, at least (whole chunks)


@dataclass(frozen=True)
class _Connection:
    topic: str
    msgtype: str
    msgdef: str


def _parses(connection: _Connection) -> bool:
    """Whether the connection's stored definition parses (a damaged record's does not)."""
    try:
        typestore_from_schema(connection.msgtype, "ros1msg", connection.msgdef)
    except (TypesysError, *DECODE_ERRORS):
        return False
    return True


@dataclass(frozen=True)
class _Chunk:
    """A chunk record: where its (compressed) data lies and how it is compressed."""

    pos: int
    data_pos: int
    data_size: int
    compression: str


class Ros1BagSource:
    """One ROS 1 ``.bag`` file."""

    def __init__(self, path: Path, *, distro_hint: str | None = None) -> None:
        self.path = path
        self.size_bytes = path.stat().st_size
        self.damage = DamageLog(path.name)
        self.distro_hint = distro_hint
        self._file: BinaryIO = path.open("rb")
        try:
            self._open()
        except BaseException:
            self._file.close()
            raise

    # --- opening ---------------------------------------------------------------------------------

    def _open(self) -> None:
        if self._file.read(len(MAGIC)) != MAGIC:
            raise LogError(f"{self.path} is not a ROS 1 bag of format 2.0")
        try:
            Header.read(self._file, RecordType.BAGHEADER)
            self._data_start = self._file.tell() + 4 + read_uint32(self._file)
        except ReaderError as err:
            raise LogError(f"{self.path} has an unreadable bag header ({err})") from err
        self._connections: dict[int, _Connection] = {}
        self._damaged: dict[int, _Connection] = {}  # connections whose definition did not parse
        self._counts: dict[int, int] = {}
        self._times: tuple[int, int] | None = None
        try:
            self._open_indexed()
        except ReaderError as err:
            self.damage.note(
                f"has no readable index ({err}; a recording that did not end cleanly?): read by "
                "scanning its chunks",
                key="index",
            )
            self._scan()

    def _open_indexed(self) -> None:
        reader = Reader(self.path)
        reader.open()
        try:
            self._chunks = [
                self._chunk_at(info.pos) for info in sorted(reader.chunk_infos, key=lambda c: c.pos)
            ]
            for c in reader.connections:
                self._connections[c.id] = _Connection(c.topic, c.msgtype, c.msgdef.data)
                self._counts[c.id] = c.msgcount
            checked: set[int] = set()  # each connection against its first chunk only
            for info in sorted(reader.chunk_infos, key=lambda c: c.pos):
                self._prefer_chunk_copies(info.pos, set(info.connection_counts) - checked)
                checked |= set(info.connection_counts)
            if reader.message_count:
                self._times = (reader.start_time, reader.end_time - 1)
        finally:
            reader.close()

    def _prefer_chunk_copies(self, pos: int, conns: set[int]) -> None:
        """For each of ``conns`` (first met in the chunk at ``pos``) whose index definition does
        not parse, the chunk's own copy of its record if that one parses (the index's is damaged,
        noted); a definition that parses nowhere stays (an incomplete one fails only if its topic
        is decoded)."""
        doubtful = {c for c in conns if not _parses(self._connections[c])}
        if not doubtful:
            return
        index_copies = {c: self._connections.pop(c) for c in doubtful}
        chunk = next(c for c in self._chunks if c.pos == pos)
        for _ in self._records(chunk, set()):  # learns the chunk's connection records
            pass
        for conn, copy in index_copies.items():
            if conn in self._connections:
                self.damage.note(
                    f"the index's record of the connection of {copy.topic} is damaged: its "
                    "definition was read from the chunk instead",
                    key=("connection", conn),
                )
            else:
                self._connections[conn] = copy

    def _chunk_at(self, pos: int) -> _Chunk:
        self._file.seek(pos)
        header = Header.read(self._file, RecordType.CHUNK)
        size = read_uint32(self._file)
        return _Chunk(pos, self._file.tell(), size, header.get_string("compression"))

    def _scan(self) -> None:
        """Find the chunks and connections by reading record headers; count the messages."""
        self._chunks = []
        pos = self._data_start
        while pos < self.size_bytes:
            self._file.seek(pos)
            try:
                header = Header.read(self._file)
                op = header.get_uint8("op")
                size = read_uint32(self._file)
            except ReaderError:
                self.damage.lose(
                    f"unreadable record header at byte {pos:,}: the remaining "
                    f"{self.size_bytes - pos:,} bytes were not read",
                    key=pos,
                    chunks=0,
                    nbytes=self.size_bytes - pos,
                    messages=None,
                )
                break
            data_pos = self._file.tell()
            if data_pos + size > self.size_bytes:
                self._lose_tail(pos, "a chunk" if op == RecordType.CHUNK else "a record")
                break
            if op == RecordType.CHUNK:
                self._chunks.append(_Chunk(pos, data_pos, size, header.get_string("compression")))
            elif op == RecordType.CONNECTION:
                self._add_connection(header, self._file, data_pos)
            pos = data_pos + size
        first, last = None, None
        for chunk in self._chunks:
            for conn, time, _ in self._records(chunk, None):
                self._counts[conn] = self._counts.get(conn, 0) + 1
                first = time if first is None else min(first, time)
                last = time if last is None else max(last, time)
        if first is not None and last is not None:
            self._times = (first, last)
        for conn, copy in self._damaged.items():  # parses in no copy: kept, fails if decoded
            self._connections.setdefault(conn, copy)

    def _lose_tail(self, pos: int, what: str) -> None:
        self.damage.lose(
            f"file ends at byte {self.size_bytes:,} inside {what} (which starts at byte {pos:,}): "
            "the messages in it were lost",
            key=pos,
            chunks=1 if what == "a chunk" else 0,
            nbytes=self.size_bytes - pos,
            messages=None,
        )

    def _add_connection(self, header: Header, stream: BinaryIO, data_pos: int) -> None:
        """A connection record whose ``header`` was read; its data, at ``data_pos`` in ``stream``
        (after the length), is a header of the type, checksum and definition."""
        try:
            conn = header.get_uint32("conn")
            if conn in self._connections:
                return
            topic = header.get_string("topic")
            stream.seek(data_pos - 4)
            fields = Header.read(stream)
            pkg, _, name = fields.get_string("type").partition("/")
            definition = fields.get_string("message_definition")
        except ReaderError:
            self.damage.note(
                f"a connection record at byte {data_pos:,} is unreadable and was skipped",
                key=("connection record", data_pos),
            )
            return
        connection = _Connection(topic, f"{pkg}/msg/{name}", definition)
        if _parses(connection):
            self._connections[conn] = connection
        else:  # a damaged copy, or an incomplete definition: another copy may parse
            self._damaged.setdefault(conn, connection)

    # --- reading ---------------------------------------------------------------------------------

    def _records(self, chunk: _Chunk, wanted: set[int] | None) -> Iterator[tuple[int, int, bytes]]:
        """``(connection, log time ns, ROS 1 payload)`` of a chunk's messages (of ``wanted``
        connections only, unless None); connection records met on the way are learned."""
        self._file.seek(chunk.data_pos)
        raw = self._file.read(chunk.data_size)
        try:
            data = io.BytesIO(decompressors[chunk.compression](raw))
        except (KeyError, OSError, ValueError, RuntimeError) as err:
            self.damage.lose(
                f"the chunk at byte {chunk.pos:,} could not be decompressed "
                f"({chunk.compression}: {err}) and was skipped",
                key=chunk.pos,
                chunks=1,
                nbytes=chunk.data_size,
                messages=None,
            )
            return
        end = len(data.getbuffer())
        while data.tell() < end:
            try:
                header = Header.read(data)
                op = header.get_uint8("op")
                size = read_uint32(data)
            except ReaderError:
                self.damage.lose(
                    f"the chunk at byte {chunk.pos:,} holds a malformed record: the rest of it "
                    "was skipped",
                    key=("record", chunk.pos),
                    chunks=0,
                    nbytes=end - data.tell(),
                    messages=None,
                )
                return
            start = data.tell()
            if op == RecordType.MSGDATA:
                conn = header.get_uint32("conn")
                if wanted is None or conn in wanted:
                    yield conn, header.get_time("time"), data.read(size)
            elif op == RecordType.CONNECTION:
                self._add_connection(header, data, start)
            data.seek(start + size)

    def topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for conn, c in sorted(self._connections.items()):
            count = self._counts.get(conn, 0)
            if c.topic in out:
                count += out[c.topic].count or 0
            out[c.topic] = TopicInfo(c.topic, c.msgtype, count, "ros1msg")  # payloads as CDR
        return out

    def time_range(self) -> tuple[int, int] | None:
        return self._times

    def schema(self, topic: str) -> SchemaText | None:
        for c in self._connections.values():
            if c.topic == topic:
                return SchemaText(c.msgtype, "ros1msg", c.msgdef.encode())
        return None

    def metadata(self) -> dict[str, dict[str, str]]:
        return {}

    def first_payload(self, topic: str) -> bytes | None:
        wanted = {conn for conn, c in self._connections.items() if c.topic == topic}
        for chunk in self._chunks:
            for conn, _, payload in self._records(chunk, wanted):
                return self._to_cdr(conn, payload)
        return None

    def _to_cdr(self, conn: int, payload: bytes) -> bytes:
        c = self._connections[conn]
        try:
            store = typestore_from_schema(c.msgtype, "ros1msg", c.msgdef)
            # not store.ros1_to_cdr: it drops a Header's seq that the bag's own definition keeps
            return bytes(store.serialize_cdr(store.deserialize_ros1(payload, c.msgtype), c.msgtype))
        except (TypesysError, *DECODE_ERRORS) as err:
            why = str(err).splitlines()[0] if str(err) else type(err).__name__
            why = why if why.isprintable() and len(why) <= 160 else f"{why[:80]!r}…"
            raise LogError(
                f"{self.path.name}: a {c.msgtype} message on {c.topic} does not match the "
                f"definition stored in the bag ({why})"
            ) from err

    def windows(self, topics: frozenset[str], advance: Advance) -> Iterator[Window]:
        wanted = {conn for conn, c in self._connections.items() if c.topic in topics}
        pending: list[tuple[int, int, bytes]] = []
        reported = 0
        for chunk in self._chunks:
            pending.extend(
                (conn, time, self._to_cdr(conn, payload))
                for conn, time, payload in self._records(chunk, wanted)
            )
            advance(chunk.data_pos + chunk.data_size - reported)
            reported = chunk.data_pos + chunk.data_size
            if len(pending) >= BATCH:
                yield self._window(pending)
                pending = []
        if pending:
            yield self._window(pending)
        advance(self.size_bytes - reported)

    def _window(self, messages: list[tuple[int, int, bytes]]) -> Window:
        n = len(messages)
        topic_of = [self._connections[conn].topic for conn, _, _ in messages]
        log_time = np.fromiter((m[1] for m in messages), np.int64, n)
        length = np.fromiter((len(m[2]) for m in messages), np.int64, n)
        offset = np.zeros(n, np.int64)
        np.cumsum(length[:-1], out=offset[1:])
        buffer = np.frombuffer(b"".join(m[2] for m in messages), np.uint8)
        names = np.asarray(topic_of)
        out = {}
        for name in sorted(set(topic_of)):
            keep = names == name
            out[name] = (log_time[keep], offset[keep], length[keep])
        return Window(buffer, out)

    def close(self) -> None:
        self._file.close()
