"""What a reader found wrong with its input, gathered while reading and reported as `Damage`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType


@dataclass(frozen=True)
class Damage:
    """What was lost or wrong in a log; falsy when the log was read whole and clean.

    ``chunks_lost``: chunks skipped (failed CRC or decompression, cut off by the end of the file).
    ``messages_lost``: messages in them, when the file's indexes say (None when some loss is of
    unknown size, e.g. a chunk cut off mid-way; then ``bytes_unread`` says how much was lost).
    ``messages_lost_by_topic``: the part of ``messages_lost`` whose topic is known.
    ``bytes_unread``: input bytes that held data but could not be read.
    ``notes``: one human sentence per problem, naming the file.
    """

    chunks_lost: int = 0
    messages_lost: int | None = 0
    bytes_unread: int = 0
    notes: tuple[str, ...] = ()
    messages_lost_by_topic: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))

    def __bool__(self) -> bool:
        return bool(self.notes)

    @property
    def data_lost(self) -> bool:
        """True when messages were lost (not only a summary or an index)."""
        return self.chunks_lost > 0 or self.bytes_unread > 0 or bool(self.messages_lost)


class DamageLog:
    """Accumulates damage for one input file; each lost chunk is counted once however often read."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.chunks_lost = 0
        self.bytes_unread = 0
        self.messages_lost = 0
        self.unknown_loss = False
        self.by_topic: dict[str, int] = {}
        self.notes: list[str] = []
        self.orphans: dict[str, int] = {}  # messages of channels defined in a lost chunk
        self._seen: set[object] = set()

    def note(self, sentence: str, *, key: object = None) -> bool:
        """Record a sentence (once per ``key``); False if ``key`` was recorded already."""
        if key is not None:
            if key in self._seen:
                return False
            self._seen.add(key)
        self.notes.append(f"{self.name}: {sentence}")
        return True

    def lose(
        self,
        sentence: str,
        *,
        key: object,
        chunks: int,
        nbytes: int,
        messages: Mapping[str, int] | None,
    ) -> None:
        """Record a loss of ``chunks`` chunks / ``nbytes`` bytes holding ``messages`` per topic."""
        if not self.note(sentence, key=key):
            return
        self.chunks_lost += chunks
        self.bytes_unread += nbytes
        if messages is None:
            self.unknown_loss = True
        else:
            for topic, n in messages.items():
                self.messages_lost += n
                self.by_topic[topic] = self.by_topic.get(topic, 0) + n

    def orphan(self, counts: Mapping[str, int], *, key: object) -> None:
        """Count messages (per channel) that cannot be read: their channel's record was lost."""
        if key in self._seen:
            return
        self._seen.add(key)
        for channel, n in counts.items():
            self.orphans[channel] = self.orphans.get(channel, 0) + n

    def all_notes(self) -> list[str]:
        notes = list(self.notes)
        if self.orphans:
            notes.append(
                f"{self.name}: {sum(self.orphans.values()):,} messages belong to channels whose "
                "definition was lost with an earlier chunk, and were skipped"
            )
        return notes


def combine(logs: list[DamageLog]) -> Damage:
    """One :class:`Damage` for several input files."""
    by_topic: dict[str, int] = {}
    for log in logs:
        for topic, n in [*log.by_topic.items(), *log.orphans.items()]:
            by_topic[topic] = by_topic.get(topic, 0) + n
    unknown = any(log.unknown_loss for log in logs)
    return Damage(
        chunks_lost=sum(log.chunks_lost for log in logs),
        messages_lost=None
        if unknown
        else sum(log.messages_lost + sum(log.orphans.values()) for log in logs),
        bytes_unread=sum(log.bytes_unread for log in logs),
        notes=tuple(n for log in logs for n in log.all_notes()),
        messages_lost_by_topic=MappingProxyType(by_topic),
    )
