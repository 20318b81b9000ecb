"""A rosbag2 sqlite3 file (``.db3``) as a :class:`~sonarcal.logs.rosio._source.Source`.

Read with the standard library's :mod:`sqlite3`, not rosbags' reader: SQL selects the wanted topics
and orders them by timestamp (rosbag2 indexes it), rows arrive in batches that become arrays in one
step, and the file can be read without a valid ``metadata.yaml``. Message definitions come from the
``message_definitions`` table (rosbag2 Iron and later); Humble files have none.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ....errors import LogError
from .._damage import DamageLog
from .._source import Advance, SchemaText, TopicInfo, Window

BATCH = 20_000  # rows per window
MAGIC = b"SQLite format 3\x00"
"""The first bytes of every sqlite3 file."""


class Db3Source:
    """One ``.db3`` file of a rosbag2 bag."""

    def __init__(self, path: Path, *, distro_hint: str | None = None) -> None:
        self.path = path
        self.size_bytes = path.stat().st_size
        self.damage = DamageLog(path.name)
        self.distro_hint = distro_hint
        if self.size_bytes == 0:
            raise LogError(f"{path} is empty (0 bytes): not a rosbag2 sqlite3 file")
        try:
            self._db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
        except sqlite3.Error as err:
            raise LogError(f"{path} cannot be opened as a sqlite3 database: {err}") from err
        try:
            self._load()
        except sqlite3.DatabaseError as err:
            self._db.close()
            raise LogError(f"{path} is not a readable rosbag2 sqlite3 file: {err}") from err
        except BaseException:
            self._db.close()
            raise

    def _tables(self) -> set[str]:
        rows = self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
        return {r[0] for r in rows}

    def _load(self) -> None:
        tables = self._tables()
        if not {"topics", "messages"} <= tables:
            raise LogError(f"{self.path} is not a rosbag2 sqlite3 file (no topics/messages tables)")
        self._topics: dict[int, tuple[str, str, str]] = {
            int(tid): (name, typ, fmt)
            for tid, name, typ, fmt in self._db.execute(
                "SELECT id, name, type, serialization_format FROM topics"
            )
        }
        self._schemas: dict[str, tuple[str, bytes]] = {}
        if "message_definitions" in tables:
            for typ, encoding, text in self._db.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
            ):
                if text and encoding in ("ros2msg", "ros2idl"):
                    self._schemas.setdefault(typ, (encoding, str(text).encode()))
        if "schema" in tables and self.distro_hint is None:
            row = self._db.execute("SELECT ros_distro FROM schema").fetchone()
            self.distro_hint = str(row[0]) if row and row[0] else None
        self._counts: dict[int, int] | None = None

    def _count(self) -> dict[int, int]:
        if self._counts is None:
            try:
                rows = self._db.execute("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id")
                self._counts = {int(t): int(n) for t, n in rows}
            except sqlite3.DatabaseError as err:
                self.damage.note(f"its messages cannot all be counted ({err})", key="count")
                self._counts = {}
        return self._counts

    def topics(self) -> dict[str, TopicInfo]:
        counts = self._count()
        out: dict[str, TopicInfo] = {}
        for tid, (name, typ, fmt) in sorted(self._topics.items()):
            encoding = self._schemas.get(typ, ("", b""))[0]
            n = counts.get(tid, 0) + (out[name].count or 0 if name in out else 0)
            out[name] = TopicInfo(name, typ, n, encoding, fmt)
        return out

    def time_range(self) -> tuple[int, int] | None:
        try:
            lo, hi = self._db.execute(
                "SELECT MIN(timestamp), MAX(timestamp) FROM messages"
            ).fetchone()
        except sqlite3.DatabaseError:
            return None
        return None if lo is None else (int(lo), int(hi))

    def schema(self, topic: str) -> SchemaText | None:
        for name, typ, _ in self._topics.values():
            if name == topic and typ in self._schemas:
                encoding, data = self._schemas[typ]
                return SchemaText(typ, encoding, data)
        return None

    def metadata(self) -> dict[str, dict[str, str]]:
        return {}

    def first_payload(self, topic: str) -> bytes | None:
        ids = [tid for tid, (name, _, _) in self._topics.items() if name == topic]
        marks = ",".join("?" * len(ids))
        try:
            row = self._db.execute(
                f"SELECT data FROM messages WHERE topic_id IN ({marks}) "
                "ORDER BY timestamp, id LIMIT 1",
                ids,
            ).fetchone()
        except sqlite3.DatabaseError:
            return None
        return None if row is None else bytes(row[0])

    def windows(self, topics: frozenset[str], advance: Advance) -> Iterator[Window]:
        ids = {tid: name for tid, (name, _, _) in self._topics.items() if name in topics}
        if not ids:
            advance(self.size_bytes)
            return
        counts = self._count()
        total = max(1, sum(counts.get(t, 0) for t in ids))
        marks = ",".join("?" * len(ids))
        done = reported = 0
        try:
            cursor = self._db.execute(
                f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) "
                "ORDER BY timestamp, id",
                list(ids),
            )
            while rows := cursor.fetchmany(BATCH):
                yield self._window(rows, ids)
                done += len(rows)
                now = min(self.size_bytes, self.size_bytes * done // total)
                advance(now - reported)
                reported = now
        except sqlite3.DatabaseError as err:
            self.damage.lose(
                f"is damaged ({err}): reading stopped after {done:,} messages",
                key="rows",
                chunks=0,
                nbytes=self.size_bytes - reported,
                messages=None,
            )
        advance(self.size_bytes - reported)

    @staticmethod
    def _window(rows: list[tuple[int, int, bytes]], ids: dict[int, str]) -> Window:
        n = len(rows)
        topic_id = np.fromiter((r[0] for r in rows), np.int64, n)
        log_time = np.fromiter((r[1] for r in rows), np.int64, n)
        datas = [r[2] for r in rows]
        length = np.fromiter(map(len, datas), np.int64, n)
        offset = np.zeros(n, np.int64)
        np.cumsum(length[:-1], out=offset[1:])
        buffer = np.frombuffer(b"".join(datas), np.uint8)
        out: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for name in sorted(set(ids.values())):
            keep = np.isin(topic_id, [t for t, n in ids.items() if n == name])
            if keep.any():
                out[name] = (log_time[keep], offset[keep], length[keep])
        return Window(buffer, out)

    def close(self) -> None:
        self._db.close()
