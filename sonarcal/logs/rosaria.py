"""A simulated ring's log rewritten as a RosAria-style ROS 1 bag (``simulate --format
ros1-pointcloud``), through rosbags' ROS 1 writer (ROS 1 Noetic types, LZ4 chunks).

Topics, as RosAria publishes them for a Pioneer (docs/simulator.md#ros-1-bags):

- ``/RosAria/sonar`` ``sensor_msgs/PointCloud`` in frame ``sonar`` (no transform anywhere, as
  RosAria): one cloud per ring cycle, when the ring's last transducer has fired (sense-and-drive
  fires the whole ring once per episode); point *i* is transducer *i*'s latest echo in the
  robot's frame, a no-echo reading at ``no_echo_range`` along its axis (ARIA's 5 m), and
  (0, 0, 0) for the transducers the ring lacks (at least 16 points: RosAria's Pioneer layout);
- ``/RosAria/pose`` ``nav_msgs/Odometry`` (``odom`` → ``base_link``) and ``/tf`` from ``/odom``;
- ``/bumper`` ``geometry_msgs/PointStamped``: the simulator's contact point in ``base_link``;
- ``/RosAria/bumper_state`` ``rosaria_phi/BumperState`` (its definition only in the bag), when
  the ring places bumpers (``[bumpers]``): the segment nearest the contact's bearing pressed from
  the contact for :data:`PRESS_S`, every segment released otherwise, at the clouds' times;
- ``/ground_truth/pose`` and ``/ground_truth/map``, which a robot's bag lacks, for scoring maps.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..core.outputs import atomic_output
from ..core.progress import ProgressFn, no_progress
from ..core.ring import BUMPER_FIELDS, Ring
from ..sim.config import SimConfig
from .rosio import open_log
from .simlog import SimulationSummary, write_simulation_log
from .topics import (
    BASE_FRAME,
    BUMPER_STATE_TYPES,
    CONTACT_TOPIC,
    GRID_TYPE,
    ODOM_FRAME,
    ODOM_TOPIC,
    ODOM_TYPE,
    POINT_CONTACT_TOPIC,
    POINT_TYPE,
    POINTCLOUD_TYPE,
    POSE_TYPE,
    ROSARIA_BUMPER_TOPIC,
    ROSARIA_POSE_TOPIC,
    ROSARIA_SONAR_TOPIC,
    TF_TOPIC,
    TF_TYPE,
    TRUE_MAP_TOPIC,
    TRUE_POSE_TOPIC,
    ring_range_topic,
)

BUMPER_TYPE = BUMPER_STATE_TYPES[0]
BUMPER_DEF = "std_msgs/Header header\nbool[] front_bumpers\nbool[] rear_bumpers\n"
HEADER_DEF = "=" * 80 + "\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n"
PRESS_S = 0.2
MIN_POINTS = 16


def _store() -> Any:
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(BUMPER_DEF, BUMPER_TYPE))
    store.register(  # tf2_msgs is not among rosbags' Noetic types
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_TYPE)
    )
    return store


def _released(ring: Ring) -> dict[str, np.ndarray]:
    """Every bumper field of ``ring``, no segment pressed."""
    return {name: np.zeros(len(ring.bumpers.get(name, ())), dtype=bool) for name in BUMPER_FIELDS}


class _Ros1Messages:
    """ROS 1 messages built from the simulator's decoded ROS 2 ones."""

    def __init__(self, store: Any) -> None:
        self.t = store.types

    def header(self, time_ns: int, frame: str) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=time_ns // 10**9, nanosec=time_ns % 10**9)
        return self.t["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)

    def pose(self, pose: Any) -> Any:
        t = self.t
        p, q = pose.position, pose.orientation
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=p.x, y=p.y, z=p.z),
            orientation=t["geometry_msgs/msg/Quaternion"](x=q.x, y=q.y, z=q.z, w=q.w),
        )

    def odometry(self, time_ns: int, odom: Any) -> Any:
        t = self.t
        v, w = odom.twist.twist.linear, odom.twist.twist.angular
        twist = t["geometry_msgs/msg/Twist"](
            linear=t["geometry_msgs/msg/Vector3"](x=v.x, y=v.y, z=v.z),
            angular=t["geometry_msgs/msg/Vector3"](x=w.x, y=w.y, z=w.z),
        )
        return t[ODOM_TYPE](
            header=self.header(time_ns, ODOM_FRAME),
            child_frame_id=BASE_FRAME,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(odom.pose.pose), covariance=np.asarray(odom.pose.covariance)
            ),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=twist, covariance=np.asarray(odom.twist.covariance)
            ),
        )

    def tf(self, time_ns: int, odom: Any) -> Any:
        t = self.t
        p, q = odom.pose.pose.position, odom.pose.pose.orientation
        transform = t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=p.x, y=p.y, z=p.z),
            rotation=t["geometry_msgs/msg/Quaternion"](x=q.x, y=q.y, z=q.z, w=q.w),
        )
        stamped = t["geometry_msgs/msg/TransformStamped"](
            header=self.header(time_ns, ODOM_FRAME), child_frame_id=BASE_FRAME, transform=transform
        )
        return t[TF_TYPE](transforms=[stamped])

    def cloud(self, time_ns: int, points: np.ndarray) -> Any:
        point = self.t["geometry_msgs/msg/Point32"]
        return self.t[POINTCLOUD_TYPE](
            header=self.header(time_ns, "sonar"),
            points=[point(x=float(x), y=float(y), z=0.0) for x, y in points],
            channels=[],
        )

    def contact(self, time_ns: int, msg: Any) -> Any:
        point = self.t["geometry_msgs/msg/Point"](x=msg.point.x, y=msg.point.y, z=msg.point.z)
        return self.t[POINT_TYPE](header=self.header(time_ns, BASE_FRAME), point=point)

    def bumpers(self, time_ns: int, pressed: dict[str, np.ndarray]) -> Any:
        return self.t[BUMPER_TYPE](header=self.header(time_ns, BASE_FRAME), **pressed)

    def true_pose(self, time_ns: int, msg: Any) -> Any:
        return self.t[POSE_TYPE](
            header=self.header(time_ns, msg.header.frame_id), pose=self.pose(msg.pose)
        )

    def true_map(self, time_ns: int, msg: Any) -> Any:
        t, info = self.t, msg.info
        meta = t["nav_msgs/msg/MapMetaData"](
            map_load_time=self.header(time_ns, "").stamp,
            resolution=info.resolution,
            width=info.width,
            height=info.height,
            origin=self.pose(info.origin),
        )
        return t[GRID_TYPE](
            header=self.header(time_ns, msg.header.frame_id), info=meta, data=np.asarray(msg.data)
        )


def _messages(path: Path, topics: list[str]) -> Iterator[tuple[int, str, Any]]:
    """Every message of ``topics`` in log-time order: (time ns, topic, decoded message)."""
    with open_log(path) as log:
        decoders = {topic: log.decoder(topic) for topic in topics}
        for window in log.iter_windows(topics):
            rows = sorted(
                (int(batch.log_time[i]), topic, i)
                for topic, batch in window.items()
                for i in range(len(batch))
            )
            for time_ns, topic, i in rows:
                yield time_ns, topic, decoders[topic](window[topic].payload(i))


def _segment_nearest(ring: Ring, bearing: float) -> dict[str, np.ndarray]:
    """Every bumper field of ``ring`` released but the segment nearest ``bearing`` (rad)."""
    pressed = _released(ring)
    field, index = min(
        ((name, i) for name, bearings in ring.bumpers.items() for i in range(len(bearings))),
        key=lambda s: abs(np.angle(np.exp(1j * (ring.bumpers[s[0]][s[1]] - bearing)))),
    )
    pressed[field][index] = True
    return pressed


def _connections(
    writer: Writer, store: Any, *, bumpers: bool
) -> tuple[dict[str, str], dict[str, Any]]:
    """The bag's topics with their types, and their connections (``BumperState``'s definition
    from :data:`BUMPER_DEF`, the others from the Noetic typestore)."""
    types = {
        ROSARIA_SONAR_TOPIC: POINTCLOUD_TYPE,
        ROSARIA_POSE_TOPIC: ODOM_TYPE,
        TF_TOPIC: TF_TYPE,
        POINT_CONTACT_TOPIC: POINT_TYPE,
        TRUE_POSE_TOPIC: POSE_TYPE,
        TRUE_MAP_TOPIC: GRID_TYPE,
        **({ROSARIA_BUMPER_TOPIC: BUMPER_TYPE} if bumpers else {}),
    }
    connections = {
        topic: writer.add_connection(
            topic, msgtype, msgdef=BUMPER_DEF + HEADER_DEF, md5sum="0" * 32
        )
        if msgtype == BUMPER_TYPE
        else writer.add_connection(topic, msgtype, typestore=store)
        for topic, msgtype in types.items()
    }
    return types, connections


def write_rosaria_bag(log: Path, bag: Path, ring: Ring) -> int:
    """Rewrite the simulated ring log ``log`` (MCAP, ``/sonar/<i>`` per transducer) as the
    RosAria-style bag ``bag`` (a new file); returns the number of messages written."""
    store = _store()
    build = _Ros1Messages(store)
    ids = [int(i) for i in ring.ids]
    ring_topics = [ring_range_topic(i) for i in ids]
    topics = [*ring_topics, ODOM_TOPIC, CONTACT_TOPIC, TRUE_POSE_TOPIC, TRUE_MAP_TOPIC]
    slot = {ring_range_topic(i): i for i in ids}
    echo = np.full(max(MIN_POINTS, max(ids) + 1), np.nan)
    released = _released(ring)
    pressed, pressed_until = released, -1  # the last bump's segment, held for PRESS_S
    written = 0
    writer = Writer(bag)
    writer.set_compression(Writer.CompressionFormat.LZ4)
    with writer:
        types, connections = _connections(writer, store, bumpers=bool(ring.bumpers))

        def write(topic: str, time_ns: int, msg: Any) -> None:
            nonlocal written
            data = store.serialize_ros1(msg, types[topic])
            writer.write(connections[topic], time_ns, bytes(data))
            written += 1

        for time_ns, topic, msg in _messages(log, topics):
            if topic in slot:  # ARIA has no "too close": such a reading is its minimum range
                echo[slot[topic]] = np.clip(float(msg.range), ring.min_range, ring.no_echo_range)
                if slot[topic] != ids[-1]:
                    continue
                points = np.zeros((echo.shape[0], 2))
                points[ids] = ring.echo_points(echo[ids])
                write(ROSARIA_SONAR_TOPIC, time_ns, build.cloud(time_ns, points))
                if ring.bumpers:
                    state = pressed if time_ns <= pressed_until else released
                    write(ROSARIA_BUMPER_TOPIC, time_ns, build.bumpers(time_ns, state))
            elif topic == ODOM_TOPIC:
                write(ROSARIA_POSE_TOPIC, time_ns, build.odometry(time_ns, msg))
                write(TF_TOPIC, time_ns, build.tf(time_ns, msg))
            elif topic == CONTACT_TOPIC:
                write(POINT_CONTACT_TOPIC, time_ns, build.contact(time_ns, msg))
                if ring.bumpers:
                    bearing = float(np.arctan2(msg.point.y, msg.point.x))
                    pressed = _segment_nearest(ring, bearing)
                    pressed_until = time_ns + round(PRESS_S * 1e9)
                    write(ROSARIA_BUMPER_TOPIC, time_ns, build.bumpers(time_ns, pressed))
            elif topic == TRUE_POSE_TOPIC:
                write(topic, time_ns, build.true_pose(time_ns, msg))
            else:
                write(topic, time_ns, build.true_map(time_ns, msg))
    return written


def write_rosaria_simulation(
    path: Path,
    config: SimConfig,
    *,
    episodes: int,
    ring: Ring,
    seed: int = 0,
    force: bool = False,
    progress: ProgressFn = no_progress,
) -> SimulationSummary:
    """:func:`~sonarcal.logs.simlog.write_simulation_log` of ``ring``, written to ``path`` as a
    RosAria-style ROS 1 bag (atomically); its summary, with the bag's path and message count."""
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "simulated.mcap"
        simulated = write_simulation_log(
            log, config, episodes=episodes, seed=seed, progress=progress, ring=ring
        )
        with atomic_output(Path(path), force=force) as tmp:
            tmp.unlink()  # rosbags' writer makes the file itself
            messages = write_rosaria_bag(log, tmp, ring)
    return replace(simulated, output=str(path), messages=messages)
