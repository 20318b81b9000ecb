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
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..core.progress import ProgressFn
from ..core.records import Odometry, Readings
from ..core.ring import Ring, pioneer3dx, transducer_of
from ..errors import LogError
from .copies import ReadingCopies
from .decode import RangeBatch, RangeFilter, add_static_transforms, decode_odometry
from .rosio import LogFile, RawBatch, TopicInfo, decode_fields, open_log, require_topics
from .sources import RangeSource, check_source_type
from .tf import StaticTree
from .topics import (
    BASE_FRAME,
    ODOM_FRAME,
    ODOM_TYPE,
    RANGE_TYPE,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    natural_key,
)
from .totals import Limits, StreamTotals, add_counts, add_limits, known_fov

FloatArray = NDArray[np.float64]
MIN_WINDOW_MESSAGES = 20_000  # messages of the wanted topics decoded together ...
MAX_WINDOW_READINGS = 500  # ... unless that many readings come first (bounds per-reading outputs)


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
        self.copies = ReadingCopies()  # exact copies of readings already read, dropped
        self._odom_store = log.typestore_for(odom_topic)
        self._watermarks: dict[str, int] = {}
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
        ranges = self.copies.drop(RangeBatch.concat(parts))
        valid, values = self.filter.apply(ranges)
        sensor = self.sensors.index(ranges.frame_id[valid])
        seen = zip(
            ranges.frame_id[valid].tolist(),
            ranges.min_range[valid].tolist(),
            ranges.max_range[valid].tolist(),
            [known_fov(fov) for fov in ranges.field_of_view[valid].tolist()],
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

    def totals(self) -> StreamTotals:
        """What this stream delivered and lost, once it has been read to the end (damage aside:
        :func:`read_logs` adds it)."""
        unmounted = self.sensors.unmounted()
        self.mounts()
        out = StreamTotals(
            readings=self.readings,
            filters=[self.filter],
            unmounted=unmounted,
            detached={  # placed, in a tree the body is not in
                frame: (self.tree.root(frame), self.body)
                for frame in sorted(unmounted)
                if self.tree.root(frame) != frame.lstrip("/")
            },
            frame_topics={f: set(t) for f, t in self.frame_topics.items()},
            untransformed=self.sensors.untransformed(self.tree, self.body),
            varying=set(self.tree.varying),
            moved=self.sensors.moved(self.tree, self.body),
            ring_defaulted=self.ring_defaulted,
            dropped_late=self.dropped_late,
            duplicates=self.copies.count,
            late_messages=self.log.late_messages,
        )
        for name, values in self.sensors.limits.items():
            add_limits(out.limits, name, values)
        for source in self.sources.values():
            out.unplaced |= source.unplaced
            out.empty_messages += source.empty_messages
            add_counts(out.empty, source.empty)
        return out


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
