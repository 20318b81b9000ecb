"""What the input streams of a run delivered and lost, summed over the inputs and recordings:
readings by kind, sensor limits, frames no transform places, drops, damage, and the warnings
that say so (:class:`StreamTotals`; :meth:`~sonarcal.logs.stream.LogStream.totals` gives one
stream's, :meth:`StreamTotals.merge` adds them)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .decode import RangeFilter
from .rosio import Damage
from .topics import natural_key

FloatArray = NDArray[np.float64]

Limits = dict[str, list[tuple[float, float, float]]]
"""Sensor frame -> the distinct (min_range m, max_range m, field_of_view rad) its readings gave,
in the order first seen (a frame normally has one; a sensor replaced or reconfigured between
logs has more)."""


UNKNOWN = float("nan")
"""The one NaN a field of view is recorded as when unknown: tuples holding it compare
equal (NaN == NaN is false, but a tuple compares identical items equal), so dict.fromkeys and
``in`` keep one entry per distinct limits, not one per reading."""


def known_fov(fov: float) -> float:
    """A field of view as recorded: itself, or :data:`UNKNOWN` when it is not finite and > 0
    (drivers that do not know the beam publish 0)."""
    return fov if math.isfinite(fov) and fov > 0 else UNKNOWN


def add_limits(limits: Limits, frame: str, values: list[tuple[float, float, float]]) -> None:
    """Record ``frame``'s limits ``values`` in ``limits`` (those not recorded yet, in order; an
    unknown field of view as :data:`UNKNOWN`, also after a trip through pickle)."""
    known = limits.setdefault(frame, [])
    for lo, hi, fov in values:
        value = (lo, hi, known_fov(fov))
        if value not in known:
            known.append(value)


def add_counts(totals: dict[str, int], counts: Mapping[str, int]) -> None:
    """Add ``counts`` into ``totals``, key by key."""
    for key, value in counts.items():
        totals[key] = totals.get(key, 0) + value


@dataclass(frozen=True)
class Dropped:
    """Readings (NaN, outside the limits) and samples or readings (no odometry, out of order)
    dropped, by reason."""

    nan: int
    out_of_limits: int
    no_odometry: int
    out_of_order: int
    duplicate: int = 0


@dataclass(frozen=True)
class DamageSummary:
    """What damage cost the inputs (``messages_lost`` None: unknown)."""

    chunks_lost: int
    messages_lost: int | None
    notes: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "chunks_lost": self.chunks_lost,
            "messages_lost": self.messages_lost,
            "notes": list(self.notes),
        }


@dataclass
class StreamTotals:
    """What the input streams delivered and lost, summed over the inputs.

    ``untransformed``: sensor frames no transform of their log placed, each with the mount (3,)
    used (a ring transducer's pose, else the body origin), for a consumer to publish.
    """

    readings: int = 0
    filters: list[RangeFilter] = field(default_factory=list)
    limits: Limits = field(default_factory=dict)
    unmounted: set[str] = field(default_factory=set)
    detached: dict[str, tuple[str, str]] = field(default_factory=dict)  # frame -> (root, body)
    frame_topics: dict[str, set[str]] = field(default_factory=dict)  # frame -> its topics
    untransformed: dict[str, FloatArray] = field(default_factory=dict)
    varying: set[str] = field(default_factory=set)
    moved: set[str] = field(default_factory=set)
    unplaced: set[str] = field(default_factory=set)
    empty: dict[str, int] = field(default_factory=dict)
    empty_messages: int = 0
    ring_defaulted: bool = False
    dropped_late: int = 0
    duplicates: int = 0
    late_messages: int = 0
    chunks_lost: int = 0
    messages_lost: int = 0
    messages_lost_unknown: bool = False
    damage_notes: list[str] = field(default_factory=list)

    def merge(self, other: StreamTotals) -> None:
        """Add the totals of later inputs (one read here, :meth:`LogStream.totals`, or a worker's)
        as if read here next."""
        self.readings += other.readings
        self.filters += other.filters
        for name, values in other.limits.items():
            add_limits(self.limits, name, values)
        self.unmounted |= other.unmounted
        for frame, where in other.detached.items():
            self.detached.setdefault(frame, where)
        for frame, mount in other.untransformed.items():
            self.untransformed.setdefault(frame, mount)
        self.varying |= other.varying
        self.moved |= other.moved
        self.unplaced |= other.unplaced
        add_counts(self.empty, other.empty)
        self.empty_messages += other.empty_messages
        self.ring_defaulted |= other.ring_defaulted
        self.dropped_late += other.dropped_late
        self.duplicates += other.duplicates
        _add_topics(self.frame_topics, other.frame_topics)
        self.late_messages += other.late_messages
        self.chunks_lost += other.chunks_lost
        self.messages_lost += other.messages_lost
        self.messages_lost_unknown |= other.messages_lost_unknown
        self.damage_notes += other.damage_notes

    def add_damage(self, damage: Damage) -> None:
        self.damage_notes.extend(damage.notes)
        self.chunks_lost += damage.chunks_lost
        if damage.messages_lost is None:
            self.messages_lost_unknown = True
        else:
            self.messages_lost += damage.messages_lost

    def reading_counts(self) -> dict[str, int]:
        """``no_echo``, ``too_close``, ``max_as_no_echo`` and the REP 117 drops."""
        f = self.filters
        return {
            "no_echo": sum(x.no_echo for x in f),
            "too_close": sum(x.too_close for x in f),
            "max_as_no_echo": sum(x.max_as_no_echo for x in f),
            "nan": sum(x.nan for x in f),
            "out_of_limits": sum(x.out_of_limits for x in f),
            "reversed_limits": sum(x.reversed_limits for x in f),
        }

    def damage(self) -> DamageSummary:
        """What damage cost the inputs read so far."""
        lost = None if self.messages_lost_unknown else self.messages_lost
        return DamageSummary(self.chunks_lost, lost, tuple(self.damage_notes))

    def dropped(self, no_odometry: int) -> Dropped:
        """The drops of the readings read so far, with ``no_odometry`` counted by the caller."""
        counts = self.reading_counts()
        return Dropped(
            counts["nan"], counts["out_of_limits"], no_odometry, self.dropped_late, self.duplicates
        )

    def warnings(self, kept: str) -> list[str]:
        """Damage (``kept`` says what was still made), unmounted sensors, dropped messages."""
        out: list[str] = []
        if self.chunks_lost or self.messages_lost or self.messages_lost_unknown:
            lost = (
                "an unknown number of" if self.messages_lost_unknown else f"{self.messages_lost:,}"
            )
            out.append(
                f"damaged input: {self.chunks_lost} chunk(s) and {lost} message(s) lost; {kept}"
            )
        return out + self.damage_notes  # notes alone when nothing was lost (a missing index)

    def frame_warnings(self) -> list[str]:
        out = [
            f"sensor frame '{frame}' is placed only by a /tf transform that changes over the log "
            "(a moving sensor is not supported); assumed at the body origin facing forward"
            if frame in self.varying
            else f"sensor frame '{frame}' is placed under '{self.detached[frame][0]}', which no "
            f"transform connects to the odometry's body frame '{self.detached[frame][1]}' (a "
            f"{self.detached[frame][1]} -> {self.detached[frame][0]} transform is missing); "
            "assumed at the body origin facing forward"
            if frame in self.detached
            else f"no /tf_static transform (nor a constant /tf one) places sensor frame "
            f"'{frame}' on the robot; assumed at the body origin facing forward"
            for frame in sorted(self.unmounted)
        ]
        out += [
            f"no transform places point frame '{frame}' of a ring topic on the robot; its points "
            "were taken in the body frame"
            for frame in sorted(self.unplaced)
        ]
        if self.ring_defaulted:
            out.append(
                "no --ring given: ring topics read with the pioneer3dx geometry (the robot "
                "RosAria and p2os drive)"
            )
        out += [
            f"sensor frame '{frame}' was placed by a /tf transform that later changed; "
            "its first value was used throughout"
            for frame in sorted(self.moved)
        ]
        if self.dropped_late:
            out.append(
                f"{self.dropped_late} message(s) older than ones already read on their topic "
                "were dropped"
            )
        shared = {f: sorted(t, key=natural_key) for f, t in self.frame_topics.items() if len(t) > 1}
        for topics in dict.fromkeys(tuple(t) for _, t in sorted(shared.items())):
            frames = [f for f, t in sorted(shared.items()) if tuple(t) == topics]
            out.append(
                f"{', '.join(topics)} give the same transducer frames ({_few(frames)}): one ring "
                "published on several topics counts each reading once per topic; give one "
                "--range-topic"
            )
        if self.duplicates:
            out.append(
                f"{self.duplicates} range reading(s) repeating one already read (same log time, "
                "frame and range: a message recorded twice, or a ring on two topics) were dropped"
            )
        return out


def _few(names: list[str], shown: int = 3) -> str:
    """``a, b, c and 5 more``."""
    more = len(names) - shown
    return ", ".join(names[:shown]) + (f" and {more} more" if more > 0 else "")


def _add_topics(totals: dict[str, set[str]], more: Mapping[str, set[str]]) -> None:
    for frame, topics in more.items():
        totals.setdefault(frame, set()).update(topics)
