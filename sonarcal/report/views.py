"""What ``plot`` and ``info`` read from logs and grids files: occupancy grids, true paths, contacts.

The adapter between :mod:`sonarcal.logs.rosio` and the figures: it streams the topics it needs once
and returns plain arrays. Occupancy grids keep the ``nav_msgs/OccupancyGrid`` conventions: ``data``
int8 ``(height, width)`` indexed ``[row = y, col = x]``, 0–100 percent, -1 unknown, and ``origin``
the pose of cell (0, 0)'s lower-left corner in ``frame``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from ..errors import LogError
from ..logs.decode import decode_planar_poses
from ..logs.rosio import Damage, LogFile, RawBatch, decode_fields, open_log, require_topics
from ..logs.sources import SUPPORTED as RANGE_SOURCES
from ..logs.sources import RangeSource
from ..logs.topics import (
    CONTACT_TOPIC,
    MAP_TOPIC,
    POINT_CONTACT_TOPIC,
    POINT_TYPE,
    TF_STATIC_TOPIC,
    TRUE_MAP_TOPIC,
    TRUE_POSE_TOPIC,
)

FloatArray = NDArray[np.float64]

_GRID_FIELDS = (
    "header.frame_id",
    "info.resolution",
    "info.width",
    "info.height",
    "info.origin.position.x",
    "info.origin.position.y",
    "info.origin.orientation.x",
    "info.origin.orientation.y",
    "info.origin.orientation.z",
    "info.origin.orientation.w",
)
_DEFAULT_JUMP = 0.5  # m: a step longer than this between two true poses is a relocation


@dataclass(frozen=True)
class OccupancyMap:
    """One ``nav_msgs/OccupancyGrid``: ``data`` (height, width) int8, ``origin`` (3,) m, m, rad."""

    data: NDArray[np.int8]
    resolution: float
    origin: FloatArray
    frame: str
    time_ns: int
    topic: str

    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) in metres."""
        return self.width * self.resolution, self.height * self.resolution

    def probabilities(self) -> np.ma.MaskedArray[Any, np.dtype[np.float64]]:
        """P(occupied) in [0, 1] per cell, masked where unknown."""
        return np.ma.masked_less(self.data.astype(np.float64), 0.0) / 100.0

    def stats(self) -> dict[str, Any]:
        """Size, resolution and what fraction of the cells is known, free and occupied."""
        known = self.data >= 0
        n = max(self.data.size, 1)
        return {
            "topic": self.topic,
            "frame": self.frame,
            "width": self.width,
            "height": self.height,
            "resolution": self.resolution,
            "size_m": [round(v, 6) for v in self.size_m],
            "origin": [round(float(v), 6) for v in self.origin],
            "known_fraction": float(np.count_nonzero(known)) / n,
            "occupied_fraction": float(np.count_nonzero(self.data > 50)) / n,
            "free_fraction": float(np.count_nonzero(known & (self.data < 50))) / n,
        }


@dataclass(frozen=True)
class GridTopic:
    """What the messages of one OccupancyGrid topic are: count, sizes, and the last map."""

    topic: str
    count: int
    frames: tuple[str, ...]
    resolutions: tuple[float, ...]
    largest: tuple[int, int]
    last: OccupancyMap | None


def _decode_map(log: LogFile, batch: RawBatch, index: int) -> OccupancyMap:
    message = log.decoder(batch.topic)(batch.payload(index))
    info = message.info
    q = info.origin.orientation
    yaw = float(se2.yaw_from_quaternion(q.x, q.y, q.z, q.w))
    data = np.asarray(message.data, dtype=np.int8)
    if data.size != info.width * info.height:
        raise LogError(
            f"{log.path}: a {batch.topic} message holds {data.size} cells, "
            f"not width × height = {info.width} × {info.height}"
        )
    return OccupancyMap(
        data.reshape(info.height, info.width).copy(),
        float(f"{float(info.resolution):.7g}"),  # float32 in the message: 0.05, not 0.0500000007
        np.array([info.origin.position.x, info.origin.position.y, yaw]),
        str(message.header.frame_id),
        int(batch.log_time[index]),
        batch.topic,
    )


class GridTopicSummary:
    """Accumulates :class:`GridTopic` of one OccupancyGrid topic, batch by batch."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.count = 0
        self.frames: set[str] = set()
        self.resolutions: set[float] = set()
        self.largest = (0, 0)
        self._last: RawBatch | None = None

    def add(self, batch: RawBatch, store: Any) -> None:
        """Count a batch of the topic; keep its last message (only that one is decoded)."""
        f = decode_fields(batch, store, _GRID_FIELDS)
        self.count += len(batch)
        self.frames |= set(f["header.frame_id"].tolist())
        self.resolutions |= {float(f"{r:.7g}") for r in f["info.resolution"].tolist()}
        cells = f["info.width"].astype(np.int64) * f["info.height"].astype(np.int64)
        big = int(np.argmax(cells))
        if cells[big] > self.largest[0] * self.largest[1]:
            self.largest = (int(f["info.width"][big]), int(f["info.height"][big]))
        self._last = RawBatch.from_payloads(
            self.topic, batch.msgtype, batch.log_time[-1:], [batch.payload(len(batch) - 1)]
        )

    def result(self, log: LogFile) -> GridTopic:
        last = None if self._last is None else _decode_map(log, self._last, 0)
        return GridTopic(
            self.topic,
            self.count,
            tuple(sorted(self.frames)),
            tuple(sorted(self.resolutions)),
            self.largest,
            last,
        )


def grid_topics(log: LogFile, topics: list[str]) -> dict[str, GridTopic]:
    """Count and describe the OccupancyGrid ``topics`` of ``log``, decoding only each last map."""
    acc = {t: GridTopicSummary(t) for t in topics}
    for window in log.iter_windows(topics):
        for topic, batch in window.items():
            acc[topic].add(batch, log.typestore_for(topic))
    return {t: a.result(log) for t, a in acc.items()}


@dataclass(frozen=True)
class WorldView:
    """One world of a simulated log and what the robot did in it (all in the ``map`` frame).

    ``paths``: true positions (k, 2) m, one array per stretch between relocations;
    ``collisions``: (m, 2) contact points m; ``readings``: range readings taken in this world;
    ``damage``: what the log lost (falsy when read whole).
    """

    truth: OccupancyMap
    index: int
    worlds: int
    paths: list[FloatArray]
    collisions: FloatArray
    readings: int
    damage: Damage = field(default_factory=Damage)


def simulator_config(record: Mapping[str, str]) -> tuple[dict[str, Any] | None, str | None]:
    """The simulator config a log's ``sonarcal`` metadata ``record`` stores: ``(config, None)``,
    ``(None, None)`` when it stores none, ``(None, why)`` when it is not a JSON object."""
    if "config" not in record:
        return None, None
    try:
        config = json.loads(record["config"])
    except json.JSONDecodeError as err:
        return None, str(err)
    return (config, None) if isinstance(config, dict) else (None, f"a {type(config).__name__}")


def _simulator_config(log: LogFile) -> dict[str, Any] | None:
    return simulator_config(log.metadata().get("sonarcal", {}))[0]


def _jump_limit(config: dict[str, Any] | None) -> tuple[float, bool]:
    """(longest step between two poses that is still driving, m; relocation after collisions?)."""
    if config is None:
        return _DEFAULT_JUMP, False
    try:
        speed = float(config["robot"]["speed"])
        rate = float(config["drive"]["odom_rate_hz"])
        relocate = config["drive"]["after_collision"] == "relocate"
    except (KeyError, TypeError, ValueError):
        return _DEFAULT_JUMP, False
    return 1.5 * speed / rate + 1e-3, bool(relocate)


def _paths_and_collisions(
    t: NDArray[np.int64],
    pose: FloatArray,
    contact_t: NDArray[np.int64],
    contact_xy: FloatArray,
    config: dict[str, Any] | None,
) -> tuple[list[FloatArray], FloatArray]:
    """A world's true paths ((k, 2) m each: the true poses (n, 3) at ``t`` cut where the robot
    jumped, or was relocated after a collision) and its collisions (c, 2) m in the world."""
    if not t.size:
        return [], np.zeros((0, 2))
    # the simulator logs a true pose exactly at each contact: the nearest earlier one is it
    at = np.clip(np.searchsorted(t, contact_t, side="right") - 1, 0, t.size - 1)
    collisions = se2.transform_points(pose[at], contact_xy)
    jump, relocate = _jump_limit(config)
    steps = np.hypot(*np.diff(pose[:, :2], axis=0).T)
    breaks = np.flatnonzero(steps > jump) + 1
    if relocate:
        breaks = np.union1d(breaks, at + 1)
    return [p for p in np.split(pose[:, :2], breaks) if len(p) > 0], collisions


def read_world(path: Path, *, index: int = 0) -> WorldView:
    """World ``index`` (0 = the first) of a simulated log: its map, true paths and collisions.

    Raises:
        LogError: not a log, no ``/ground_truth/map`` or ``/ground_truth/pose`` (not simulated),
            or fewer worlds than ``index + 1``.
    """
    with open_log(path) as log:
        require_topics(log, {"ground-truth map": TRUE_MAP_TOPIC, "true pose": TRUE_POSE_TOPIC})
        topics = log.topics()
        contact = next(  # the simulator's contact points: ROS 2 logs' topic, or RosAria bags'
            (
                t
                for t in (CONTACT_TOPIC, POINT_CONTACT_TOPIC)
                if t in topics and topics[t].msgtype == POINT_TYPE
            ),
            None,
        )
        sources = {  # every range topic, its readings counted (a ring's without its geometry)
            t: RangeSource(t, i.msgtype, log.typestore_for(t))
            for t, i in topics.items()
            if i.msgtype in RANGE_SOURCES
        }
        wanted = [TRUE_MAP_TOPIC, TRUE_POSE_TOPIC, *([contact] if contact else []), *sources]
        map_times: list[int] = []
        chosen: OccupancyMap | None = None
        times, poses, contacts_t, contacts_xy, ranges_t = [], [], [], [], []
        for window in log.iter_windows(wanted):
            if TRUE_MAP_TOPIC in window:
                batch = window[TRUE_MAP_TOPIC]
                for i in range(len(batch)):
                    if len(map_times) == index:
                        chosen = _decode_map(log, batch, i)
                    map_times.append(int(batch.log_time[i]))
            if TRUE_POSE_TOPIC in window:
                batch = window[TRUE_POSE_TOPIC]
                times.append(batch.log_time.astype(np.int64))
                store = log.typestore_for(TRUE_POSE_TOPIC)
                poses.append(decode_planar_poses(batch, store, "pose")[0])
            if contact is not None and contact in window:
                batch = window[contact]
                f = decode_fields(batch, log.typestore_for(contact), ["point.x", "point.y"])
                contacts_t.append(batch.log_time.astype(np.int64))
                contacts_xy.append(np.column_stack([f["point.x"], f["point.y"]]))
            for topic in sources.keys() & window.keys():
                batch = window[topic]
                counts = sources[topic].counts(batch)
                ranges_t.append(np.repeat(batch.log_time.astype(np.int64), counts))
            if len(map_times) > index + 1:
                break  # the next world has begun: everything of this one has been read
        config = _simulator_config(log)
        worlds = topics[TRUE_MAP_TOPIC].count or len(map_times)
        damage = log.damage
    if chosen is None:
        raise LogError(
            f"{path} holds {worlds} world(s) on {TRUE_MAP_TOPIC}; "
            f"world {index} does not exist (worlds count from 0)"
        )
    start = map_times[index] if index else np.iinfo(np.int64).min  # all before it: the first
    end = map_times[index + 1] if index + 1 < len(map_times) else np.iinfo(np.int64).max
    t = np.concatenate(times) if times else np.zeros(0, np.int64)
    pose = np.concatenate(poses) if poses else np.zeros((0, 3))
    keep = (t >= start) & (t < end)
    t, pose = t[keep], pose[keep]
    ct = np.concatenate(contacts_t) if contacts_t else np.zeros(0, np.int64)
    cxy = np.concatenate(contacts_xy) if contacts_xy else np.zeros((0, 2))
    keep_c = (ct >= start) & (ct < end)
    paths, collisions = _paths_and_collisions(t, pose, ct[keep_c], cxy[keep_c], config)
    rt = np.concatenate(ranges_t) if ranges_t else np.zeros(0, np.int64)
    readings = int(np.count_nonzero((rt >= start) & (rt < end)))
    return WorldView(chosen, index, worlds, paths, collisions, readings, damage)


@dataclass(frozen=True)
class GridsView:
    """The fused map of a grids file, and the ground truth to compare it with.

    ``truth_pose``: the pose (3,) of the truth's frame (``map``) in the fused map's frame
    (``odom``), from the grids file's static ``map`` → ``odom`` (convert writes it for simulated
    input: the first reading's true pose against its odometry); None when the file has none.
    ``maps``: how many maps the fused topic holds (the last is the whole drive's); ``damage``:
    what the file lost (falsy when read whole).
    """

    fused: OccupancyMap
    truth: OccupancyMap | None
    truth_pose: FloatArray | None
    maps: int
    damage: Damage = field(default_factory=Damage)


def _static_pose(log: LogFile, parent: str, child: str) -> FloatArray | None:
    """``child``'s pose (3,) in ``parent`` from the log's ``/tf_static``, if it has that edge."""
    if TF_STATIC_TOPIC not in log.topics():
        return None
    decode = log.decoder(TF_STATIC_TOPIC)
    found = None
    for window in log.iter_windows([TF_STATIC_TOPIC]):
        for payload in window[TF_STATIC_TOPIC].payloads():
            for tf in decode(payload).transforms:
                if (tf.header.frame_id.lstrip("/"), tf.child_frame_id.lstrip("/")) == (
                    parent,
                    child,
                ):
                    t, q = tf.transform.translation, tf.transform.rotation
                    yaw = float(se2.yaw_from_quaternion(q.x, q.y, q.z, q.w))
                    found = np.array([t.x, t.y, yaw])
    return found


def read_grids(path: Path, *, topic: str = MAP_TOPIC) -> GridsView:
    """The last map on ``topic`` of a grids file, and its ground truth placed in its frame.

    Raises:
        LogError: not a log, no such topic, or no readable map on it.
    """
    with open_log(path) as grids:
        require_topics(grids, {"fused map": topic})
        wanted = [topic] + ([TRUE_MAP_TOPIC] if TRUE_MAP_TOPIC in grids.topics() else [])
        found = grid_topics(grids, wanted)
        fused = found[topic].last
        if fused is None:
            raise LogError(f"{path}: topic {topic} holds no readable map")
        truth = found[TRUE_MAP_TOPIC].last if TRUE_MAP_TOPIC in found else None
        odom_in_map = None
        if truth is not None:
            odom_in_map = _static_pose(grids, truth.frame.lstrip("/"), fused.frame.lstrip("/"))
        damage = grids.damage
    pose = None if odom_in_map is None else se2.invert(odom_in_map)
    return GridsView(fused, truth, pose, found[topic].count, damage)
