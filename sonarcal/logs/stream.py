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

from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..core.progress import ProgressFn
from ..core.records import Odometry, Readings
from ..errors import LogError
from .decode import RangeFilter, add_static_transforms, decode_odometry, decode_ranges
from .rosio import Damage, LogFile, RawBatch, TopicInfo, decode_fields, open_log, require_topics
from .tf import StaticTree
from .topics import TF_STATIC_TOPIC, TF_TOPIC

FloatArray = NDArray[np.float64]
MIN_WINDOW_MESSAGES = 20_000  # messages of the wanted topics decoded together ...
MAX_WINDOW_READINGS = 500  # ... unless that many readings come first (bounds per-reading outputs)


@dataclass
class SensorFrames:
    """Sensor frames seen in Range messages, each with its mount in the body frame."""

    frames: list[str] = field(default_factory=list)
    mounts: list[FloatArray | None] = field(default_factory=list)
    limits: dict[str, tuple[float, float, float]] = field(default_factory=dict)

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
        return np.array([np.zeros(3) if m is None else m for m in self.mounts]).reshape(-1, 3)

    def unmounted(self) -> set[str]:
        """Frames no static transform placed on the body."""
        return {f for f, m in zip(self.frames, self.mounts, strict=True) if m is None}

    def need_tf(self, tree: StaticTree) -> bool:
        """Whether ``/tf`` may still place or move a sensor: no frame yet, one unmounted, or one
        mounted through a ``/tf`` edge."""
        return not self.frames or bool(self.unmounted()) or any(map(tree.via_tf, self.frames))

    def moved(self, tree: StaticTree, body: str) -> set[str]:
        """Mounted frames whose transform no longer gives the mount used (a changed ``/tf``)."""
        out = set()
        for frame, mount in zip(self.frames, self.mounts, strict=True):
            now = tree.pose(frame, body)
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
        range_topic, odom_topic: the ``sensor_msgs/Range`` and ``nav_msgs/Odometry`` topics.
        tree: static transforms, shared by the inputs of one run (``/tf_static`` is added).
        max_is_no_echo: a reading equal to ``max_range`` means no echo.
        required: further topics the log must have, by role (e.g. ``{"contact": …}``).
        optional: further topics streamed when the log has them.
        readings_only: stream the range topic alone (odometry windows stay empty).

    Raises:
        LogError: a required topic is missing (the message lists what the log has).
    """

    def __init__(
        self,
        log: LogFile,
        *,
        range_topic: str,
        odom_topic: str,
        tree: StaticTree,
        max_is_no_echo: bool = False,
        required: Mapping[str, str] | None = None,
        optional: Collection[str] = (),
        readings_only: bool = False,
    ) -> None:
        self.log = log
        self.tree = tree
        self.range_topic = range_topic
        self.odom_topic = odom_topic
        self.topics: dict[str, TopicInfo] = require_topics(
            log, {"range": range_topic, "odometry": odom_topic, **(required or {})}
        )
        have = log.topics()
        self.wanted = [range_topic, odom_topic, *(required or {}).values()]
        self.wanted += [
            t for t in (TF_STATIC_TOPIC, TF_TOPIC, *optional) if t in have and t not in self.wanted
        ]
        if readings_only:
            self.wanted = [range_topic]
        self.body = "base_link"
        self.odom_frame = "odom"
        self._frames_known = False
        self.sensors = SensorFrames()
        self.filter = RangeFilter(max_is_no_echo=max_is_no_echo)
        self.readings = 0  # range messages seen
        self.dropped_late = 0
        self._stores = {t: log.typestore_for(t) for t in (range_topic, odom_topic)}
        self._watermarks: dict[str, int] = {}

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
            if TF_TOPIC in raw and self.sensors.need_tf(self.tree):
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
            readings += len(window[self.range_topic]) if self.range_topic in window else 0
            if messages >= MIN_WINDOW_MESSAGES or readings >= MAX_WINDOW_READINGS:
                yield {topic: RawBatch.concat(parts) for topic, parts in pending.items()}
                pending, messages, readings = {}, 0, 0
        if pending:
            yield {topic: RawBatch.concat(parts) for topic, parts in pending.items()}

    def _odometry(self, raw: dict[str, RawBatch]) -> Odometry:
        if self.odom_topic not in raw:
            return _no_odometry()
        batch = raw[self.odom_topic]
        decoded = decode_odometry(batch, self._stores[self.odom_topic])
        keep = self.take(self.odom_topic, decoded.time_ns)
        if not self._frames_known and decoded.child_frame_id.size:
            self.body = str(decoded.child_frame_id[0]).lstrip("/") or "base_link"
            parent = decode_fields(batch, self._stores[self.odom_topic], ("header.frame_id",))
            self.odom_frame = str(parent["header.frame_id"][0]).lstrip("/") or "odom"
            self._frames_known = True
        return Odometry(decoded.time_ns[keep], decoded.pose[keep])

    def _readings(self, raw: dict[str, RawBatch]) -> Readings:
        if self.range_topic not in raw:
            return _no_readings()
        ranges = decode_ranges(raw[self.range_topic], self._stores[self.range_topic])
        self.readings += ranges.time_ns.size
        valid, values = self.filter.apply(ranges)
        keep = valid & self.take(self.range_topic, ranges.time_ns)
        sensor = self.sensors.index(ranges.frame_id[keep])
        for name, lo, hi, fov in zip(
            ranges.frame_id[keep].tolist(),
            ranges.min_range[keep].tolist(),
            ranges.max_range[keep].tolist(),
            ranges.field_of_view[keep].tolist(),
            strict=True,
        ):
            self.sensors.limits.setdefault(name, (lo, hi, fov))
        return Readings(ranges.time_ns[keep], values[keep], sensor)


@dataclass
class StreamTotals:
    """What the input streams delivered and lost, summed over the inputs."""

    readings: int = 0
    filters: list[RangeFilter] = field(default_factory=list)
    limits: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    unmounted: set[str] = field(default_factory=set)
    varying: set[str] = field(default_factory=set)
    moved: set[str] = field(default_factory=set)
    dropped_late: int = 0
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
        self.late_messages += stream.log.late_messages
        for name, value in stream.sensors.limits.items():
            self.limits.setdefault(name, value)
        self.unmounted |= stream.sensors.unmounted()
        self.moved |= stream.sensors.moved(stream.tree, stream.body)
        self.varying |= stream.tree.varying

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
        }

    def damage_summary(self) -> dict[str, object]:
        return {
            "chunks_lost": self.chunks_lost,
            "messages_lost": None if self.messages_lost_unknown else self.messages_lost,
            "notes": self.damage_notes,
        }

    def warnings(self, kept: str) -> list[str]:
        """Damage (``kept`` says what was still made), unmounted sensors, dropped messages."""
        out: list[str] = []
        if self.damage_notes:
            lost = (
                "an unknown number of" if self.messages_lost_unknown else f"{self.messages_lost:,}"
            )
            out.append(
                f"damaged input: {self.chunks_lost} chunk(s) and {lost} message(s) lost; {kept}"
            )
            out.extend(self.damage_notes)
        return out

    def frame_warnings(self) -> list[str]:
        out = [
            f"sensor frame '{frame}' is placed only by a /tf transform that changes over the log "
            "(a moving sensor is not supported); assumed at the body origin facing forward"
            if frame in self.varying
            else f"no /tf_static transform (nor a constant /tf one) places sensor frame "
            f"'{frame}' on the robot; assumed at the body origin facing forward"
            for frame in sorted(self.unmounted)
        ]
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
