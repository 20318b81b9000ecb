"""What ``extract`` and ``convert`` share: streaming range logs window by window, decoded.

:func:`read_logs` opens each input in turn (progress over the inputs' bytes, damage recorded and,
with ``strict``, refused); :class:`LogStream` streams one open log as :class:`Window`\\ s: the
valid range readings (REP 117 via :class:`~sonarcal.logs.decode.RangeFilter`) with the index of
their sensor frame, the odometry of the body frame, the raw batches of every other wanted topic,
and ``/tf_static`` added to a :class:`~sonarcal.logs.tf.StaticTree` as it arrives. ``/tf`` is
added too (static while constant) in the windows where a sensor frame still needs it: while none is
known yet, one has no mount, or one's mount came through ``/tf`` (to see whether it changes); a log
whose sensors ``/tf_static`` places never pays for decoding ``/tf``. Messages older than one already
read on their topic (an out-of-order chunk) are dropped and counted.
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.progress import ProgressFn
from ..core.records import Odometry, Readings
from ..core.ring import Ring, pioneer3dx, transducer_of
from ..errors import LogError
from .decode import RangeBatch, RangeFilter, add_static_transforms, decode_odometry
from .rosio import Damage, LogFile, RawBatch, TopicInfo, decode_fields, open_log, require_topics
from .sources import RangeSource, check_source_type
from .tf import StaticTree
from .topics import BASE_FRAME, ODOM_FRAME, ODOM_TYPE, RANGE_TYPE, TF_STATIC_TOPIC, TF_TOPIC

FloatArray = NDArray[np.float64]
MIN_WINDOW_MESSAGES = 20_000  # messages of the wanted topics decoded together ...
MAX_WINDOW_READINGS = 500  # ... unless that many readings come first (bounds per-reading outputs)


Limits = dict[str, list[tuple[float, float, float]]]
"""Sensor frame -> the distinct (min_range m, max_range m, field_of_view rad) its readings gave,
in the order first seen (a frame normally has one; a sensor replaced or reconfigured between
logs has more)."""


UNKNOWN = float("nan")
"""The one NaN a field of view is recorded as when unknown: tuples holding it compare
equal (NaN == NaN is false, but a tuple compares identical items equal), so dict.fromkeys and
``in`` keep one entry per distinct limits, not one per reading."""


def _known(fov: float) -> float:
    """A field of view as recorded: itself, or :data:`UNKNOWN` when it is not finite and > 0
    (drivers that do not know the beam publish 0)."""
    return fov if math.isfinite(fov) and fov > 0 else UNKNOWN


def add_limits(limits: Limits, frame: str, values: list[tuple[float, float, float]]) -> None:
    """Record ``frame``'s limits ``values`` in ``limits`` (those not recorded yet, in order; an
    unknown field of view as :data:`UNKNOWN`, also after a trip through pickle)."""
    known = limits.setdefault(frame, [])
    for lo, hi, fov in values:
        value = (lo, hi, _known(fov))
        if value not in known:
            known.append(value)


@dataclass
class SensorFrames:
    """Sensor (transducer) frames seen in readings, each with its mount in the body frame.

    A frame's mount comes from the transform tree, else (with a ``ring``) from the ring transducer
    its name numbers (``sonar_3`` → transducer 3).
    """

    frames: list[str] = field(default_factory=list)
    mounts: list[FloatArray | None] = field(default_factory=list)
    limits: Limits = field(default_factory=dict)
    ring: Ring | None = None

    def index(self, frame_ids: NDArray[np.str_]) -> NDArray[np.int64]:
        """The index of each reading's frame (new frames are appended)."""
        names, inverse = np.unique(frame_ids, return_inverse=True)
        lookup = []
        for name in names.tolist():
            if name not in self.frames:
                self.frames.append(name)
                self.mounts.append(None)
            lookup.append(self.frames.index(name))
        return np.asarray(lookup, dtype=np.int64)[inverse]

    def resolve(self, tree: StaticTree, body: str) -> FloatArray:
        """(s, 3) mounts; frames without a transform yet are the identity (retried later)."""
        for i, frame in enumerate(self.frames):
            if self.mounts[i] is None:
                self.mounts[i] = tree.pose(frame, body)
            if self.mounts[i] is None:
                self.mounts[i] = self._ring_mount(frame)
        return np.array([np.zeros(3) if m is None else m for m in self.mounts]).reshape(-1, 3)

    def _ring_mount(self, frame: str) -> FloatArray | None:
        transducer = transducer_of(frame)
        if self.ring is None or transducer is None:
            return None
        return self.ring.pose_of(transducer)

    def transducer(self, index: int) -> int | None:
        """The ring number of sensor ``index``'s frame (``sonar_3`` → 3), None without one."""
        return transducer_of(self.frames[index])

    def unmounted(self) -> set[str]:
        """Frames no static transform placed on the body."""
        return {f for f, m in zip(self.frames, self.mounts, strict=True) if m is None}

    def untransformed(self, tree: StaticTree, body: str) -> dict[str, FloatArray]:
        """Frames no transform of the log places, each with the mount (3,) used for it: its
        ring transducer's pose, else the body origin (call after :meth:`resolve`)."""
        return {
            frame: np.zeros(3) if mount is None else mount
            for frame, mount in zip(self.frames, self.mounts, strict=True)
            if tree.pose(frame, body) is None
        }

    def need_tf(self, tree: StaticTree, body: str) -> bool:
        """Whether ``/tf`` may still place or move a sensor: no frame yet, one unmounted that no
        static transform places, or one mounted through a ``/tf`` edge. (A frame that
        ``/tf_static`` places needs no ``/tf``: decoding a window's ``/tf`` — one transform per
        odometry message in most logs — cost a quarter of extract's time.)"""
        unplaced = any(
            mount is None and tree.pose(frame, body) is None
            for frame, mount in zip(self.frames, self.mounts, strict=True)
        )
        return not self.frames or unplaced or any(map(tree.via_tf, self.frames))

    def moved(self, tree: StaticTree, body: str) -> set[str]:
        """Mounted frames whose transform no longer gives the mount used (a changed ``/tf``)."""
        out = set()
        for frame, mount in zip(self.frames, self.mounts, strict=True):
            now = tree.pose(frame, body)
            now = self._ring_mount(frame) if now is None else now
            if mount is not None and (now is None or not np.allclose(now, mount)):
                out.add(frame)
        return out


@dataclass(frozen=True)
class Window:
    """One window of a log: decoded readings and odometry, raw batches of the other topics."""

    readings: Readings
    odometry: Odometry
    batches: dict[str, RawBatch]


def _no_readings() -> Readings:
    return Readings(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64))


def _no_odometry() -> Odometry:
    return Odometry(np.zeros(0, np.int64), np.zeros((0, 3)))


class LogStream:
    """One open log streamed as :class:`Window`\\ s (see the module docstring).

    Args:
        log: the open log.
        range_topic: the range sources: a topic name or glob (``'/sonar/*'``), or several; each
            a ``sensor_msgs/Range``, PointCloud, PointCloud2 or SonarArray topic
            (:mod:`sonarcal.logs.sources`).
        odom_topic: the ``nav_msgs/Odometry`` topic.
        tree: static transforms, shared by the inputs of one run (``/tf_static`` is added).
        ring: the ring geometry for transducer frames without a transform and for ring topics
            (default for those: ``pioneer3dx``, the robot RosAria and p2os drive).
        max_is_no_echo: a reading equal to ``max_range`` means no echo.
        required: further topics the log must have, by role (e.g. ``{"contact": …}``).
        optional: further topics streamed when the log has them.
        readings_only: stream the range topics alone (odometry windows stay empty).

    Raises:
        LogError: a required topic is missing (the message lists what the log has), or a range
            topic is of no supported type.
    """

    def __init__(
        self,
        log: LogFile,
        *,
        range_topic: str | Sequence[str],
        odom_topic: str,
        tree: StaticTree,
        ring: Ring | None = None,
        max_is_no_echo: bool = False,
        required: Mapping[str, str] | None = None,
        optional: Collection[str] = (),
        readings_only: bool = False,
    ) -> None:
        self.log = log
        self.tree = tree
        self.range_topics = match_range_topics(log, range_topic)
        self.odom_topic = odom_topic
        ranges = {f"range {t}": t for t in self.range_topics}
        self.topics: dict[str, TopicInfo] = require_topics(
            log, {**ranges, "odometry": odom_topic, **(required or {})}
        )
        odom_type = self.topics["odometry"].msgtype
        if odom_type != ODOM_TYPE and not readings_only:
            raise LogError(
                f"{log.path}: odometry topic {odom_topic} is {odom_type}; --odom-topic needs "
                f"{ODOM_TYPE}"
            )
        self.sources = self._sources(ring)
        have = log.topics()
        self.wanted = [*self.range_topics, odom_topic, *(required or {}).values()]
        self.wanted += [
            t for t in (TF_STATIC_TOPIC, TF_TOPIC, *optional) if t in have and t not in self.wanted
        ]
        if readings_only:
            self.wanted = list(self.range_topics)
        self.body = BASE_FRAME
        self.odom_frame = ODOM_FRAME
        self._frames_known = False
        self.ring_defaulted = ring is None and any(s.ring for s in self.sources.values())
        self.sensors = SensorFrames(ring=ring or self._default_ring())
        self.filter = RangeFilter(max_is_no_echo=max_is_no_echo)
        self.readings = 0  # transducer readings seen (ring slots without a reading excluded)
        self.dropped_late = 0
        self.duplicates = 0  # readings repeating one already read (same topic, time, frame, range)
        self._odom_store = log.typestore_for(odom_topic)
        self._watermarks: dict[str, int] = {}
        self._latest: RangeBatch | None = None  # the readings at the newest log time read
        self.frame_topics: dict[str, set[str]] = {}  # transducer frame -> the topics giving it

    def _sources(self, ring: Ring | None) -> dict[str, RangeSource]:
        out = {}
        for topic in self.range_topics:
            msgtype = self.topics[f"range {topic}"].msgtype
            check_source_type(topic, msgtype)
            store = self.log.typestore_for(topic)
            ring_for = None if msgtype == RANGE_TYPE else (ring or pioneer3dx())
            out[topic] = RangeSource(topic, msgtype, store, ring_for)
        return out

    def _default_ring(self) -> Ring | None:
        return pioneer3dx() if self.ring_defaulted else None

    def take(self, topic: str, time_ns: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Which messages (k,) are not older than what ``topic`` already delivered."""
        watermark = self._watermarks.get(topic, -1)
        keep = time_ns >= watermark
        self.dropped_late += int(np.count_nonzero(~keep))
        if keep.any():
            self._watermarks[topic] = int(time_ns[keep].max())
        return keep

    def mounts(self) -> FloatArray:
        """(s, 3) pose of each sensor frame seen so far in the body frame (identity if unknown)."""
        return self.sensors.resolve(self.tree, self.body)

    def windows(self, progress: ProgressFn) -> Iterator[Window]:
        """Every window of the log, in order.

        Consecutive reader windows are merged until they hold :data:`MIN_WINDOW_MESSAGES`
        messages or :data:`MAX_WINDOW_READINGS` readings: decoding a batch has a fixed cost, and
        logs closed chunk by chunk every few seconds (as ``sonarcal simulate`` does) would
        otherwise pay it per chunk; the reading bound keeps what a consumer holds per reading
        (convert's maps) small.
        """
        for raw in self._merged(self.log.iter_windows(self.wanted, progress=progress)):
            if TF_STATIC_TOPIC in raw:
                self._add_tf(raw[TF_STATIC_TOPIC], on_tf=False)
            readings = self._readings(raw)
            if TF_TOPIC in raw and self.sensors.need_tf(self.tree, self.body):
                self._add_tf(raw[TF_TOPIC], on_tf=True)
            yield Window(readings, self._odometry(raw), raw)

    def _add_tf(self, batch: RawBatch, *, on_tf: bool) -> None:
        decode = self.log.decoder(batch.topic)
        add_static_transforms(self.tree, [decode(p) for p in batch.payloads()], on_tf=on_tf)

    def _merged(self, windows: Iterator[dict[str, RawBatch]]) -> Iterator[dict[str, RawBatch]]:
        pending: dict[str, list[RawBatch]] = {}
        messages = readings = 0
        for window in windows:
            for topic, batch in window.items():
                pending.setdefault(topic, []).append(batch)
                messages += len(batch)
            readings += sum(len(window[t]) for t in self.range_topics if t in window)
            if messages >= MIN_WINDOW_MESSAGES or readings >= MAX_WINDOW_READINGS:
                yield {topic: RawBatch.concat(parts) for topic, parts in pending.items()}
                pending, messages, readings = {}, 0, 0
        if pending:
            yield {topic: RawBatch.concat(parts) for topic, parts in pending.items()}

    def _odometry(self, raw: dict[str, RawBatch]) -> Odometry:
        if self.odom_topic not in raw:
            return _no_odometry()
        batch = raw[self.odom_topic]
        decoded = decode_odometry(batch, self._odom_store)
        keep = self.take(self.odom_topic, decoded.time_ns)
        if not self._frames_known and decoded.child_frame_id.size:
            self.body = str(decoded.child_frame_id[0]).lstrip("/") or BASE_FRAME
            parent = decode_fields(batch, self._odom_store, ("header.frame_id",))
            self.odom_frame = str(parent["header.frame_id"][0]).lstrip("/") or ODOM_FRAME
            self._frames_known = True
        return Odometry(decoded.time_ns[keep], decoded.pose[keep])

    def _readings(self, raw: dict[str, RawBatch]) -> Readings:
        parts = [self._decoded(t, raw[t]) for t in self.range_topics if t in raw]
        if not parts:
            return _no_readings()
        ranges = self._new(RangeBatch.concat(parts))
        valid, values = self.filter.apply(ranges)
        sensor = self.sensors.index(ranges.frame_id[valid])
        seen = zip(
            ranges.frame_id[valid].tolist(),
            ranges.min_range[valid].tolist(),
            ranges.max_range[valid].tolist(),
            [_known(fov) for fov in ranges.field_of_view[valid].tolist()],
            strict=True,
        )
        for name, lo, hi, fov in dict.fromkeys(seen):
            add_limits(self.sensors.limits, name, [(lo, hi, fov)])
        return Readings(ranges.time_ns[valid], values[valid], sensor)

    def _decoded(self, topic: str, batch: RawBatch) -> RangeBatch:
        """The transducer readings of one range topic's batch that are not late."""
        ranges = self.sources[topic].decode(batch, lambda frame: self.tree.pose(frame, self.body))
        self.readings += ranges.time_ns.size
        for frame in np.unique(ranges.frame_id).tolist():
            self.frame_topics.setdefault(frame, set()).add(topic)
        return ranges.select(self.take(topic, ranges.time_ns))

    def _new(self, ranges: RangeBatch) -> RangeBatch:
        """``ranges`` (a window's, every topic's, in time order) without the exact copies of a
        reading already read (same log time, frame and range: a message recorded twice, or one
        ring published on two topics at once), counted."""
        before = self._latest
        times = (
            ranges.time_ns if before is None else np.concatenate([before.time_ns, ranges.time_ns])
        )
        if not (np.diff(np.sort(times)) == 0).any():  # no two at one time: no copy
            copy = np.zeros(ranges.time_ns.shape[0], dtype=bool)
        else:
            both = ranges if before is None else RangeBatch.concat([before, ranges])
            joined = np.argsort(times, kind="stable")  # both = joined entries in this order
            order = np.lexsort((both.range_m, both.frame_id, both.time_ns))  # ties: earlier first
            t, f, r = both.time_ns[order], both.frame_id[order], both.range_m[order]
            repeat = np.zeros(order.shape[0], dtype=bool)
            repeat[1:] = (t[1:] == t[:-1]) & (f[1:] == f[:-1]) & (r[1:] == r[:-1])
            at = joined[order[repeat]]  # the copies' places among before's, then ranges'
            offset = 0 if before is None else before.time_ns.shape[0]
            copy = np.zeros(ranges.time_ns.shape[0], dtype=bool)
            copy[at[at >= offset] - offset] = True
        self.duplicates += int(np.count_nonzero(copy))
        kept = ranges.select(~copy) if copy.any() else ranges
        pool = kept if before is None else RangeBatch.concat([before, kept])
        if pool.time_ns.size:
            self._latest = pool.select(pool.time_ns == pool.time_ns.max())
        return kept


def match_range_topics(log: LogFile, patterns: str | Sequence[str]) -> list[str]:
    """The log's topics that the names or globs ``patterns`` match, in pattern order.

    Raises:
        LogError: a pattern matches no topic (the message lists what the log has).
    """
    have = list(log.topics())
    out: list[str] = []
    for pattern in [patterns] if isinstance(patterns, str) else patterns:
        if not any(c in pattern for c in "*?["):
            require_topics(log, {"range": pattern})
            found = [pattern]
        else:
            found = sorted(fnmatch.filter(have, pattern), key=natural_key)
        if not found:
            raise LogError(
                f"{log.path}: no topic matches {pattern!r}; it has: {log.describe_topics()}"
            )
        out += [t for t in found if t not in out]
    return out


def natural_key(name: str) -> tuple[str, int]:
    """Sort key putting ``/sonar/2`` before ``/sonar/10`` (and ``sonar_2`` before ``sonar_10``)."""
    head = name.rstrip("0123456789")
    return head, int(name[len(head) :] or -1)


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

    def add_stream(self, stream: LogStream) -> None:
        """Count one input's stream once it has been read to the end."""
        self.readings += stream.readings
        self.filters.append(stream.filter)
        self.dropped_late += stream.dropped_late
        self.duplicates += stream.duplicates
        _add_topics(self.frame_topics, stream.frame_topics)
        self.late_messages += stream.log.late_messages
        for name, values in stream.sensors.limits.items():
            add_limits(self.limits, name, values)
        self.unmounted |= stream.sensors.unmounted()
        for frame in stream.sensors.unmounted():
            if stream.tree.root(frame) != frame.lstrip("/"):  # placed, off the body's tree
                self.detached.setdefault(frame, (stream.tree.root(frame), stream.body))
        stream.mounts()
        for frame, mount in stream.sensors.untransformed(stream.tree, stream.body).items():
            self.untransformed.setdefault(frame, mount)
        self.moved |= stream.sensors.moved(stream.tree, stream.body)
        self.varying |= stream.tree.varying
        self.ring_defaulted |= stream.ring_defaulted
        for source in stream.sources.values():
            self.unplaced |= source.unplaced
            self.empty_messages += source.empty_messages
            for frame, count in source.empty.items():
                self.empty[frame] = self.empty.get(frame, 0) + count

    def merge(self, other: StreamTotals) -> None:
        """Add the totals of inputs read elsewhere (a worker) as if read here next."""
        self.readings += other.readings
        self.filters += other.filters
        for name, values in other.limits.items():
            add_limits(self.limits, name, values)
        self.unmounted |= other.unmounted
        for frame, where in other.detached.items():
            self.detached.setdefault(frame, where)
        self.varying |= other.varying
        self.moved |= other.moved
        self.unplaced |= other.unplaced
        for frame, count in other.empty.items():
            self.empty[frame] = self.empty.get(frame, 0) + count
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


def input_size(path: Path) -> float:
    """Bytes of a log file or of every file in a rosbag2 folder (0 if missing)."""
    if path.is_dir():
        return float(sum(p.stat().st_size for p in path.rglob("*") if p.is_file()))
    return float(path.stat().st_size) if path.exists() else 0.0


def read_logs(
    paths: list[Path],
    run: Callable[[LogFile, ProgressFn], None],
    *,
    strict: bool,
    totals: StreamTotals,
    progress: ProgressFn,
) -> None:
    """Open each input in order and ``run(log, progress)`` on it; record its damage.

    ``progress`` sees bytes over all inputs.

    Raises:
        LogError: an input is not a log, or (with ``strict``) is damaged.
    """
    sizes = [input_size(p) for p in paths]
    total = float(sum(sizes))
    for index, path in enumerate(paths):
        offset = sum(sizes[:index])

        def report(done: float, _total: float, status: str = "", base: float = offset) -> None:
            progress(base + done, total, status)

        with open_log(path) as log:
            run(log, report)
            damage = log.damage
        if damage.data_lost and strict:
            raise LogError(f"{path} is damaged ({'; '.join(damage.notes)}); --strict refuses it")
        totals.add_damage(damage)
