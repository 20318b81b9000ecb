"""``sonarcal info``: what a log, samples, statistics, model, maps or grids file holds, as a frozen
description.

:func:`describe` detects the kind from the file itself (a folder or MCAP/SQLite magic: a log, or a
grids file when it carries ``/sonarcal/…`` occupancy grids; a zip: an ``.npz`` whose ``meta``
names its kind) and returns its :mod:`~sonarcal.report.description` (``to_json()`` for
``--json``); it never prints. A log is read whole once, so that damage anywhere in it is found.
"""

from __future__ import annotations

import datetime as dt
import fnmatch
import posixpath
import shlex
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from ..core.npzfile import KINDS, npz_kind
from ..core.ring import Ring
from ..errors import InputError, unreadable
from ..logs.contacts import SUPPORTED as CONTACT_TYPES
from ..logs.decode import decode_ranges
from ..logs.rosio import (
    LOG_SIGNATURES,
    Damage,
    LogFile,
    RawBatch,
    TopicInfo,
    decode_fields,
    open_log,
)
from ..logs.tf import TF_TOLERANCE
from ..logs.topics import (
    BASE_FRAME,
    CONTACT_TOPIC,
    GRID_TYPE,
    GRIDS_PREFIX,
    ODOM_TOPIC,
    ODOM_TYPE,
    POINTCLOUD2_TYPE,
    POINTCLOUD_TYPE,
    RANGE_TOPIC,
    RANGE_TYPE,
    SONAR_ARRAY_TYPE,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    natural_key,
)
from .description import (
    ContactEntry,
    Description,
    LogDamage,
    LogDescription,
    MapEntry,
    MapsDescription,
    MapSize,
    MapStats,
    ModelDescription,
    OdometryEntry,
    SamplesDescription,
    SensorEntry,
    StatsDescription,
    TopicEntry,
    TransducerEntry,
    TransformEntry,
    WriterRecord,
)
from .npzinfo import describe_maps, describe_model, describe_samples, describe_stats
from .transducers import TransducerTable
from .views import GridTopic, GridTopicSummary, OccupancyMap, simulator_config

__all__ = [  # the descriptions live in .description; these five and their union are re-exported
    "Description",
    "LogDescription",
    "MapsDescription",
    "ModelDescription",
    "SamplesDescription",
    "StatsDescription",
    "describe",
    "describe_log",
    "describe_maps",
    "describe_model",
    "describe_samples",
    "describe_stats",
    "detect_kind",
]

Kind = Literal["log", "grids", "samples", "model", "stats", "maps"]
_NPZ_DESCRIPTIONS: dict[str, Callable[[Path], Description]] = {
    "samples": describe_samples,
    "model": describe_model,
    "stats": describe_stats,
    "maps": describe_maps,
}
ZIP_MAGIC = b"PK\x03\x04"


def detect_kind(path: Path) -> Kind:
    """The kind of file at ``path`` from its content (not its name).

    Raises:
        InputError: it does not exist, or is none of the six kinds.
    """
    path = Path(path)
    if path.is_dir():
        return _log_or_grids(path)
    if not path.is_file():
        raise InputError(f"{path} does not exist")
    try:
        with path.open("rb") as stream:
            head = stream.read(16)
    except OSError as err:
        raise InputError(unreadable(path, err)) from err
    if head.startswith(LOG_SIGNATURES):
        return _log_or_grids(path)
    if head.startswith(ZIP_MAGIC):
        kind = npz_kind(path)
        if kind in KINDS:
            return kind  # type: ignore[return-value]
        raise InputError(f"{path} is an .npz file but not one sonarcal writes (kind={kind!r})")
    raise InputError(
        f"{path} is not a log, samples, statistics, model, maps or grids file (a log is an MCAP, "
        "a .db3, a rosbag2 folder or a ROS 1 .bag)"
    )


def _log_or_grids(path: Path) -> Kind:
    with open_log(path) as log:
        return "grids" if _is_grids(log) else "log"


def _is_grids(log: LogFile) -> bool:
    return (
        any(
            t.startswith(GRIDS_PREFIX) and info.msgtype == GRID_TYPE
            for t, info in log.topics().items()
        )
        or log.metadata().get("sonarcal", {}).get("command") == "convert"
    )


def describe(path: Path, *, ring: Ring | None = None) -> Description:
    """The description of any sonarcal input or output (``docs/formats.md`` lists its JSON);
    ``ring`` places a log's transducer frames that no transform places.

    Raises:
        InputError, LogError: the file is not one of the six kinds, or is unreadable.
    """
    path = Path(path)
    kind = detect_kind(path)
    if kind in ("log", "grids"):
        return describe_log(path, ring=ring)
    return _NPZ_DESCRIPTIONS[kind](path)


# ----------------------------------------------------------------------------- logs


class _RangeTopic:
    """Readings of one Range topic, per sensor frame (decoded at once at the end: cheaper than
    window by window when a window holds one reading)."""

    def __init__(self, topic: str, msgtype: str) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.times: list[NDArray[np.int64]] = []
        self.payloads: list[bytes] = []

    def add(self, batch: RawBatch) -> None:
        self.times.append(batch.log_time)
        self.payloads += batch.payloads()

    def sensors(self, store: Any) -> list[SensorEntry]:
        """One entry per ``header.frame_id``: limits, counts of every kind of reading."""
        if not self.payloads:
            return []
        batch = RawBatch.from_payloads(
            self.topic, self.msgtype, np.concatenate(self.times), self.payloads
        )
        r = decode_ranges(batch, store)
        out = []
        for frame in np.unique(r.frame_id).tolist():
            pick = r.frame_id == frame
            s, lo, hi = r.range_m[pick], r.min_range[pick], r.max_range[pick]
            finite = np.isfinite(s)
            valid = finite & (s >= lo) & (s <= hi)
            out.append(
                SensorEntry(
                    topic=self.topic,
                    frame_id=frame,
                    readings=int(s.size),
                    min_range=_f32(lo[0]),
                    max_range=_f32(hi[0]),
                    field_of_view=_f32(r.field_of_view[pick][0]),
                    valid=int(np.count_nonzero(valid)),
                    no_echo=int(np.count_nonzero(s == np.inf)),
                    too_close=int(np.count_nonzero(s == -np.inf)),
                    nan=int(np.count_nonzero(np.isnan(s))),
                    outside_limits=int(np.count_nonzero(finite & ~valid)),
                    range_seen=(_f32(s[finite].min()), _f32(s[finite].max()))
                    if finite.any()
                    else None,
                )
            )
        return out


def _f32(value: float) -> float:
    """A float32 field as the decimal it was written as (0.15, not 0.15000000596)."""
    return float(f"{float(value):.7g}")


def _first_frames(batch: RawBatch, store: Any) -> tuple[str, str]:
    f = decode_fields(batch, store, ["header.frame_id", "child_frame_id"])
    return str(f["header.frame_id"][0]), str(f["child_frame_id"][0])


def _iso(time_ns: int) -> str:
    stamp = dt.datetime.fromtimestamp(time_ns / 1e9, tz=dt.UTC)
    return stamp.isoformat(timespec="milliseconds").replace("+00:00", "Z")


class _LogScan:
    """One pass over a log's windows, collecting what :func:`describe_log` reports of its
    streams: Range readings, range sources, grids, odometry frames, ``/tf_static`` and ``/tf``."""

    def __init__(self, log: LogFile, ring: Ring | None) -> None:
        self.log = log
        self.topics = log.topics()
        self.transducers = TransducerTable(log, ring)
        self.ranges = {
            t: _RangeTopic(t, i.msgtype) for t, i in self.topics.items() if i.msgtype == RANGE_TYPE
        }
        self.maps = {
            t: GridTopicSummary(t) for t, i in self.topics.items() if i.msgtype == GRID_TYPE
        }
        self.odometry: dict[str, tuple[str, str]] = {}  # topic: (frame_id, child_frame_id)
        self.statics: dict[str, TransformEntry] = {}
        self.on_tf: dict[str, TransformEntry | None] = {}  # None: it changed

    def run(self) -> None:
        """Read every window of the CDR topics."""
        readable = [t for t, i in self.topics.items() if i.message_encoding == "cdr"]
        for window in self.log.iter_windows(readable):
            for topic, batch in window.items():
                self._add(topic, batch)

    def _add(self, topic: str, batch: RawBatch) -> None:
        if topic in self.transducers.sources:
            self.transducers.add(batch)
        if topic in self.ranges:
            self.ranges[topic].add(batch)
        elif topic in self.maps:
            self.maps[topic].add(batch, self.log.typestore_for(topic))
        elif self.topics[topic].msgtype == ODOM_TYPE and topic not in self.odometry:
            self.odometry[topic] = _first_frames(batch, self.log.typestore_for(topic))
        elif topic in (TF_STATIC_TOPIC, TF_TOPIC):
            decode = self.log.decoder(topic)
            messages = [decode(p) for p in batch.payloads()]
            if topic == TF_TOPIC:
                _add_tf(self.on_tf, messages)
            else:
                _add_static(self.statics, messages)
            self.transducers.add_transforms(messages, on_tf=topic == TF_TOPIC)

    def body_frame(self) -> str:
        """The body frame: the first odometry topic's child frame, else ``base_link``."""
        child = next(iter(self.odometry.values()), ("", BASE_FRAME))[1]
        return child.lstrip("/") or BASE_FRAME

    def sensors(self) -> tuple[SensorEntry, ...]:
        return tuple(
            e for t, r in self.ranges.items() for e in r.sensors(self.log.typestore_for(t))
        )

    def transducer_entries(self) -> tuple[TransducerEntry, ...]:
        return tuple(self.transducers.entries(self.body_frame()))

    def odometry_entries(self) -> tuple[OdometryEntry, ...]:
        return tuple(
            OdometryEntry(topic=t, frame_id=f[0], child_frame_id=f[1], count=self.topics[t].count)
            for t, f in self.odometry.items()
        )

    def contacts(self) -> tuple[ContactEntry, ...]:
        return tuple(
            ContactEntry(topic=t, type=i.msgtype, count=i.count)
            for t, i in self.topics.items()
            if i.msgtype in CONTACT_TYPES
        )

    def map_entries(self) -> tuple[MapEntry, ...]:
        return tuple(_map_entry(m.result(self.log)) for m in self.maps.values())


def describe_log(path: Path, *, ring: Ring | None = None) -> LogDescription:
    """Topics, types, counts, duration, sensors, transducers, static frames, maps and damage of
    a log (``ring``: see :class:`~sonarcal.report.transducers.TransducerTable`)."""
    with open_log(path) as log:
        grids = _is_grids(log)
        scan = _LogScan(log, ring)
        scan.run()
        span = log.time_range()
        duration = 0.0 if span is None else (span[1] - span[0]) / 1e9
        sensors = scan.sensors()
        transducers = scan.transducer_entries()
        odometry, contacts = scan.odometry_entries(), scan.contacts()
        return LogDescription(
            kind="grids" if grids else "log",
            path=str(path),
            files=tuple(str(p) for p in log.parts),
            size_bytes=log.size_bytes,
            start=None if span is None else _iso(span[0]),
            duration_s=duration,
            topics=_topic_entries(scan.topics, duration),
            sensors=sensors,
            transducers=transducers,
            empty_ring_messages=scan.transducers.empty_messages(),
            odometry=odometry,
            contacts=contacts,
            tf_static=tuple(scan.statics[child] for child in sorted(scan.statics)),
            tf_constant=tuple(e for _, e in sorted(scan.on_tf.items()) if e is not None),
            maps=scan.map_entries(),
            simulated=_simulated(log.metadata()),
            damage=_damage_entry(log.damage),
            late_messages=log.late_messages,
            notices=tuple(log.notices),
            extract_command=None
            if grids
            else _extract_command(
                path,
                _read_once(transducers, scan.topics),
                list(scan.topics),
                odometry,
                contacts,
            ),
        )


def _topic_entries(topics: Mapping[str, TopicInfo], duration_s: float) -> tuple[TopicEntry, ...]:
    """Each topic's type, message count and mean rate (Hz; None without messages or duration)."""
    return tuple(
        TopicEntry(
            topic=t,
            type=i.msgtype,
            count=i.count,
            rate_hz=None if not i.count or duration_s <= 0 else round(i.count / duration_s, 3),
        )
        for t, i in topics.items()
    )


def _damage_entry(damage: Damage) -> LogDamage:
    """What the reader lost to damage."""
    return LogDamage(
        chunks_lost=damage.chunks_lost,
        messages_lost=damage.messages_lost,
        notes=tuple(damage.notes),
        messages_lost_by_topic=dict(damage.messages_lost_by_topic),
        bytes_unread=damage.bytes_unread,
    )


def _transform_entry(tf: Any) -> TransformEntry:
    """A ``geometry_msgs/msg/TransformStamped`` as parent, child, x, y, z (m) and yaw (rad)."""
    t, q = tf.transform.translation, tf.transform.rotation
    return TransformEntry(
        parent=tf.header.frame_id.lstrip("/"),
        child=tf.child_frame_id.lstrip("/"),
        x=float(t.x),
        y=float(t.y),
        z=float(t.z),
        yaw=float(se2.yaw_from_quaternion(q.x, q.y, q.z, q.w)),
    )


def _add_static(statics: dict[str, TransformEntry], messages: list[Any]) -> None:
    """Every transform of ``tf2_msgs/msg/TFMessage`` messages, by child frame (latest wins)."""
    for message in messages:
        for tf in message.transforms:
            statics[tf.child_frame_id.lstrip("/")] = _transform_entry(tf)


def _add_tf(on_tf: dict[str, TransformEntry | None], messages: list[Any]) -> None:
    """``/tf`` transforms by child frame: the first value while every later one equals it (a
    constant transform, static for sonarcal), None once one differs."""
    for message in messages:
        for tf in message.transforms:
            entry = _transform_entry(tf)
            first = on_tf.setdefault(entry.child, entry)
            if first is not None and not _same_transform(first, entry):
                on_tf[entry.child] = None


def _same_transform(a: TransformEntry, b: TransformEntry) -> bool:
    """Same parent, and x, y, yaw within :data:`~sonarcal.logs.tf.TF_TOLERANCE`."""
    delta = [a.x - b.x, a.y - b.y, float(se2.wrap_angle(a.yaw - b.yaw))]
    return bool(a.parent == b.parent and max(map(abs, delta)) <= TF_TOLERANCE)


def _map_entry(grid: GridTopic) -> MapEntry:
    return MapEntry(
        topic=grid.topic,
        count=grid.count,
        frames=tuple(grid.frames),
        resolutions=tuple(grid.resolutions),
        largest=MapSize(width=grid.largest[0], height=grid.largest[1]),
        last=None if grid.last is None else _map_stats(grid.last),
    )


def _map_stats(grid: OccupancyMap) -> MapStats:
    """:meth:`~sonarcal.report.views.OccupancyMap.stats` of a map, typed."""
    stats = grid.stats()
    return MapStats(**{**stats, "size_m": tuple(stats["size_m"]), "origin": tuple(stats["origin"])})


def _simulated(metadata: Mapping[str, Mapping[str, str]]) -> WriterRecord | None:
    record = metadata.get("sonarcal")
    if not record:
        return None
    fields: dict[str, str | int] = {k: v for k, v in record.items() if k != "config"}
    for key in ("episodes", "seed"):
        value = fields.get(key)
        if isinstance(value, str) and value.isdigit():
            fields[key] = int(value)
    _, why = simulator_config(record)
    return WriterRecord(
        fields=fields,
        config_error=None
        if why is None
        else (
            "the simulator config stored in the log's 'sonarcal' metadata is not a JSON "
            f"object ({why}); plot --log uses the default speed and odometry rate instead"
        ),
    )


def _extract_command(
    path: Path,
    sources: Sequence[str],
    topics: Sequence[str],
    odometry: Sequence[OdometryEntry],
    contacts: Sequence[ContactEntry],
) -> str | None:
    """The ``sonarcal extract`` command for a log with these range ``sources`` (see
    :func:`_read_once`), ``topics`` (all of them) and streams, when they make one clear: the
    first odometry and contact topics that hold messages."""
    sources = sorted(sources, key=natural_key)
    odom = next((o.topic for o in odometry if o.count != 0), None)
    contact = next((c.topic for c in contacts if c.count != 0), None)
    if not sources or odom is None or contact is None:
        return None
    args = ["sonarcal", "extract", str(path), "-o", "samples.npz"]
    if sources != [RANGE_TOPIC]:
        args += _range_topic_args(sources, topics)
    if odom != ODOM_TOPIC:
        args += ["--odom-topic", odom]
    if contact != CONTACT_TOPIC:
        args += ["--contact-topic", contact]
    return shlex.join(args)


_RING_PREFERENCE = (POINTCLOUD_TYPE, POINTCLOUD2_TYPE, SONAR_ARRAY_TYPE)


def _read_once(
    transducers: Sequence[TransducerEntry], topics: Mapping[str, TopicInfo]
) -> list[str]:
    """The range topics that read every transducer once: of topics giving the same frames (a
    RosAria ring on ``/RosAria/sonar``, ``/RosAria/sonar_pointcloud2`` and ``/sonar``), the one
    with the most readings (then PointCloud, PointCloud2, SonarArray)."""
    frames: dict[str, set[str]] = {}
    readings: dict[str, int] = {}
    for t in transducers:
        frames.setdefault(t.topic, set()).add(t.frame_id)
        readings[t.topic] = readings.get(t.topic, 0) + t.readings

    def rank(topic: str) -> tuple[int, int]:
        kind = topics[topic].msgtype
        return -readings[topic], _RING_PREFERENCE.index(kind) if kind in _RING_PREFERENCE else -1

    chosen: list[str] = []
    covered: set[str] = set()
    for topic in sorted(frames, key=rank):
        if not frames[topic] & covered:
            chosen.append(topic)
            covered |= frames[topic]
    return chosen


def _range_topic_args(sources: Sequence[str], topics: Sequence[str]) -> list[str]:
    """``--range-topic`` for the ``sources``: one glob (``'/sonar/*'``) when one matches them
    and no other topic, else each by name."""
    parent = posixpath.dirname(sources[0])
    glob = f"{parent}/*"
    if len(sources) > 1 and sorted(fnmatch.filter(topics, glob)) == sorted(sources):
        return ["--range-topic", glob]
    return [arg for topic in sources for arg in ("--range-topic", topic)]
