"""What every kind of input file (an MCAP file, a rosbag2 ``.db3``) offers the log reader."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from ._damage import DamageLog


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a log: ROS type ``pkg/msg/Name``, message count (None if unknown), encodings."""

    topic: str
    msgtype: str
    count: int | None
    schema_encoding: str
    message_encoding: str = "cdr"


@dataclass(frozen=True)
class SchemaText:
    """A message definition as stored in a file: encoding ``ros2msg``/``ros2idl`` (or empty)."""

    msgtype: str
    encoding: str
    data: bytes


@dataclass(frozen=True, eq=False)
class Window:
    """Messages of some topics found together: ``(log_time, offset, length)`` arrays per topic.

    Offsets index ``buffer``; nothing is sorted yet.
    """

    buffer: np.ndarray
    topics: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]


Advance = Callable[[int], None]


class Source(Protocol):
    """One input file."""

    path: Path
    size_bytes: int
    damage: DamageLog
    distro_hint: str | None

    def topics(self) -> dict[str, TopicInfo]: ...

    def time_range(self) -> tuple[int, int] | None: ...

    def schema(self, topic: str) -> SchemaText | None: ...

    def first_payload(self, topic: str) -> bytes | None: ...

    def metadata(self) -> dict[str, dict[str, str]]: ...

    def windows(self, topics: frozenset[str], advance: Advance) -> Iterator[Window]: ...

    def close(self) -> None: ...


def merge_topic_info(a: TopicInfo, b: TopicInfo) -> TopicInfo:
    """The same topic seen in two channels or files: counts add up (None if either is unknown)."""
    count = None if a.count is None or b.count is None else a.count + b.count
    return TopicInfo(
        a.topic, a.msgtype, count, a.schema_encoding or b.schema_encoding, a.message_encoding
    )
