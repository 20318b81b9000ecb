"""Reading logs: MCAP files, rosbag2 folders (split ``.mcap`` or ``.db3``), ROS 1 bags, damage.

:func:`open_log` gives a :class:`LogFile` that lists topics, builds decoders from the schemas stored
in the log, and streams the messages of chosen topics as :class:`RawBatch` windows in bounded
memory, each topic's messages in non-decreasing log time. What was lost to damage is in
:attr:`LogFile.damage`. See ``docs/logs.md`` for the rules.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from rosbags.typesys import TypesysError
from rosbags.typesys.store import Typestore

from ...core.progress import ProgressFn, no_progress
from ...errors import LogError, unreadable
from ._damage import Damage, DamageLog, combine
from ._source import Source, TopicInfo, merge_topic_info
from .bags.db3 import MAGIC as DB3_MAGIC
from .bags.db3 import Db3Source
from .bags.folders import bag_files
from .bags.ros1 import MAGIC as ROS1_MAGIC
from .bags.ros1 import Ros1BagSource
from .batch import RawBatch
from .cdr.schemas import DECODE_ERRORS, fallback_typestore, typestore_from_schema
from .mcap.channels import summary_topics
from .mcap.records import MAGIC as MCAP_MAGIC
from .mcap.source import McapSource


class LogFile:
    """An open log (one or more files). Use as a context manager, or call :meth:`close`."""

    def __init__(self, path: Path, sources: list[Source], extra: DamageLog) -> None:
        self.path = path
        self.parts = [s.path for s in sources]
        self.size_bytes = sum(s.size_bytes for s in sources)
        self.late_messages = 0
        self.notices: list[str] = []
        self._sources = sources
        self._extra = extra
        self._topics: dict[str, TopicInfo] | None = None
        self._stores: dict[str, Typestore] = {}
        self._distro = next((s.distro_hint for s in sources if s.distro_hint), None)

    def __enter__(self) -> LogFile:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        for source in self._sources:
            source.close()

    @property
    def damage(self) -> Damage:
        """What was lost or wrong so far; complete once an iteration over the log has finished."""
        return combine([self._extra, *(s.damage for s in self._sources)])

    def topics(self) -> dict[str, TopicInfo]:
        """Topic name -> :class:`TopicInfo` (from the summary when intact, else from a scan)."""
        if self._topics is None:
            out: dict[str, TopicInfo] = {}
            for source in self._sources:
                for name, info in source.topics().items():
                    have = out.get(name)
                    if have is not None and info.msgtype and have.msgtype != info.msgtype:
                        raise LogError(
                            f"{self.path}: topic {name} has type {have.msgtype} in one file and "
                            f"{info.msgtype} in {source.path.name}"
                        )
                    out[name] = info if have is None else merge_topic_info(have, info)
            self._topics = dict(sorted(out.items()))
        return self._topics

    def time_range(self) -> tuple[int, int] | None:
        """(first, last) log time in ns over all messages, or None if the log holds none."""
        ranges = [r for s in self._sources if (r := s.time_range()) is not None]
        if not ranges:
            return None
        return min(r[0] for r in ranges), max(r[1] for r in ranges)

    def metadata(self) -> dict[str, dict[str, str]]:
        """MCAP metadata records by name (e.g. ``sonarcal``), merged over the files."""
        out: dict[str, dict[str, str]] = {}
        for source in self._sources:
            out.update(source.metadata())
        return out

    def describe_topics(self) -> str:
        """``/a (pkg/msg/A, 12 messages), /b (…)`` for error messages."""
        parts = []
        for info in self.topics().values():
            count = "? messages" if info.count is None else f"{info.count:,} messages"
            parts.append(f"{info.topic} ({info.msgtype or 'unknown type'}, {count})")
        return ", ".join(parts) if parts else "no topics"

    def _info(self, topic: str) -> TopicInfo:
        info = self.topics().get(topic)
        if info is None:
            raise LogError(self._missing_message(topic))
        if info.message_encoding != "cdr":
            raise LogError(
                f"{self.path}: topic {topic} is encoded as {info.message_encoding!r}, not 'cdr': "
                "sonarcal reads ROS 2 (CDR) messages only"
            )
        return info

    def _missing_message(self, topic: str, role: str = "") -> str:
        what = f"topic {topic} (the {role} topic)" if role else f"topic {topic}"
        damage = self.damage
        hint = f" (the log is damaged: {damage.notes[0]})" if damage.notes else ""
        return f"{self.path} has no {what}; it has: {self.describe_topics()}{hint}"

    def typestore_for(self, topic: str) -> Typestore:
        """A typestore that decodes ``topic``: from the log's own schema, else a distro's."""
        if topic in self._stores:
            return self._stores[topic]
        info = self._info(topic)
        schemas = [(s, t) for s in self._sources if (t := s.schema(topic)) is not None]
        store: Typestore | None = None
        for source, text in schemas:
            if not text.data.strip() or text.encoding not in ("ros2msg", "ros2idl", "ros1msg"):
                continue
            try:
                candidate = typestore_from_schema(text.msgtype, text.encoding, text.data.decode())
            except (TypesysError, UnicodeDecodeError) as err:
                self.notices.append(
                    f"{source.path.name}: the schema of {topic} ({text.msgtype}) does not parse "
                    f"({err}); the next available definition is used"
                )
                continue
            if store is None:
                store = candidate
            elif candidate.generate_msgdef(info.msgtype, ros_version=2) != store.generate_msgdef(
                info.msgtype, ros_version=2
            ):
                raise LogError(
                    f"{self.path}: topic {topic} has different definitions of {info.msgtype} in "
                    f"different files ({source.path.name}); read those files separately"
                )
        if store is None:
            store, distro = fallback_typestore(
                info.msgtype, hint=self._distro, sample=lambda: self._first_payload(topic)
            )
            self.notices.append(
                f"the log stores no usable definition of {info.msgtype} (topic {topic}): "
                f"decoded with the {distro} definitions"
            )
        self._stores[topic] = store
        return store

    def _first_payload(self, topic: str) -> bytes | None:
        for source in self._sources:
            payload = source.first_payload(topic)
            if payload is not None:
                return payload
        return None

    def decoder(self, topic: str) -> Callable[[bytes | memoryview], Any]:
        """A function payload -> rosbags message object for ``topic`` (raises LogError if bad)."""
        store = self.typestore_for(topic)
        msgtype = self._info(topic).msgtype

        def decode(payload: bytes | memoryview) -> Any:
            try:
                return store.deserialize_cdr(payload, msgtype)
            except DECODE_ERRORS as err:
                raise LogError(
                    f"{self.path}: a message of {topic} does not decode as {msgtype}: {err}"
                ) from err

        return decode

    def iter_windows(
        self, topics: Collection[str], *, progress: ProgressFn = no_progress
    ) -> Iterator[dict[str, RawBatch]]:
        """Stream ``topics`` as windows ``{topic: RawBatch}`` (topics without messages left out).

        A window is one chunk, or consecutive chunks whose wanted messages' log times overlap,
        merged; within it each batch is sorted by log time (stable). Messages older than a message
        of an earlier window are still yielded, and counted in :attr:`late_messages`. ``progress``
        gets input bytes done and :attr:`size_bytes`.
        """
        wanted = frozenset(topics)
        types = {t: self._info(t).msgtype for t in sorted(wanted)}
        self.late_messages = 0
        total = self.size_bytes
        done = 0

        def advance(n: int) -> None:
            nonlocal done
            done += n
            progress(float(done), float(total), "reading")

        watermark: int | None = None
        for source in self._sources:
            start = done
            for window in source.windows(wanted, advance):
                batches: dict[str, RawBatch] = {}
                newest = watermark
                for topic, arrays in window.topics.items():
                    log_time, offset, length = arrays
                    if len(log_time) > 1 and np.any(log_time[1:] < log_time[:-1]):
                        order = np.argsort(log_time, kind="stable")
                        log_time, offset, length = log_time[order], offset[order], length[order]
                    if watermark is not None:
                        self.late_messages += int(np.count_nonzero(log_time < watermark))
                    last = int(log_time[-1])
                    newest = last if newest is None else max(newest, last)
                    batches[topic] = RawBatch(
                        topic, types[topic], log_time, window.buffer, offset, length
                    )
                watermark = newest
                yield batches
            done = start + source.size_bytes
            progress(float(done), float(total), "reading")


LOG_SIGNATURES = (MCAP_MAGIC, DB3_MAGIC, ROS1_MAGIC)
"""The first bytes of each kind of log file :func:`open_log` reads (MCAP, sqlite3, ROS 1 bag)."""
LOG_SUFFIXES = (".mcap", ".db3", ".bag")
"""The names those files end in (a rosbag2 folder's other files hold no messages)."""


def open_log(path: str | Path) -> LogFile:
    """Open a ``.mcap`` file, a ``.db3`` file, a rosbag2 folder or a ROS 1 ``.bag``.

    Raises:
        LogError: the path is missing or not a log (see ``docs/logs.md``).
    """
    path = Path(path)
    extra = DamageLog(path.name)
    if not path.exists():
        raise LogError(f"{path} does not exist")
    if path.is_dir():
        bag = bag_files(path)
        for note in bag.notes:
            extra.notes.append(note)
        for rel in bag.missing:
            extra.lose(
                f"metadata.yaml lists {rel}, which is missing: its messages were lost",
                key=rel,
                chunks=0,
                nbytes=0,
                messages=None,
            )
        sources: list[Source] = []
        errors: list[LogError] = []
        try:
            for file in bag.files:
                try:
                    sources.append(_open_file(file, bag.distro_hint))
                except LogError as err:
                    errors.append(err)
                    extra.lose(
                        f"{file.name} cannot be read and was skipped ({err})",
                        key=file,
                        chunks=0,
                        nbytes=0,
                        messages=None,
                    )
        except BaseException:
            for source in sources:
                source.close()
            raise
        if not sources:
            raise errors[0]
        return LogFile(path, sources, extra)
    if not path.is_file():
        raise LogError(f"{path} is neither a file nor a folder")
    return LogFile(path, [_open_file(path, None)], extra)


def topic_names(path: str | Path) -> frozenset[str]:
    """The log's topic names, as :meth:`LogFile.topics` has them; an intact MCAP file's from its
    summary's Channel records alone (:mod:`.mcap.channels`), without opening it for reading.

    Raises:
        LogError: as :func:`open_log`.
    """
    path = Path(path)
    if path.is_file() and path.suffix != ".db3":
        try:
            names = summary_topics(path)
        except OSError as err:
            raise LogError(unreadable(path, err)) from err
        if names is not None:
            return names
    with open_log(path) as log:
        return frozenset(log.topics())


def _open_file(path: Path, distro_hint: str | None) -> Source:
    try:
        if path.suffix == ".db3":
            return Db3Source(path, distro_hint=distro_hint)
        with path.open("rb") as stream:
            if stream.read(len(ROS1_MAGIC)) == ROS1_MAGIC:
                return Ros1BagSource(path)
        source: Source = McapSource(path)
    except OSError as err:
        raise LogError(unreadable(path, err)) from err
    source.distro_hint = distro_hint
    return source


def require_topics(log: LogFile, wanted: Mapping[str, str]) -> dict[str, TopicInfo]:
    """Check that the log has each topic of ``wanted`` (role -> topic name); role -> TopicInfo.

    Raises:
        LogError: a topic is missing (the message lists the topics and types the log has) or is
            not CDR-encoded.
    """
    have = log.topics()
    for role, topic in wanted.items():
        if topic not in have:
            raise LogError(log._missing_message(topic, role))
    return {role: log._info(topic) for role, topic in wanted.items()}
