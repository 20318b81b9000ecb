"""A scripted drive of a Pioneer 3-DX's front ring, written two ways with rosbags' writers.

- ROS 2 (rosbag2 MCAP): transducer *i* publishes ``sensor_msgs/msg/Range`` on ``/sonar/<i>`` in
  frame ``sonar_<i>``, placed by ``/tf_static`` from ARIA's table; ``/odom``; ``/bumper``
  (PointStamped).
- ROS 1 (``.bag``, RosAria's layout): ``/RosAria/sonar`` PointCloud of 16 points in frame
  ``sonar`` (no transform anywhere), the rear 8 always (0, 0, 0), no echo at 5 m;
  ``/RosAria/sonar_pointcloud2`` the same points; ``/sonar`` as p2os ``SonarArray``
  (definition only in the bag); ``/RosAria/pose`` Odometry; ``/RosAria/bumper_state`` of the
  custom ``rosaria_phi/BumperState`` (front segment 2 pressed for 0.2 s from the bump);
  ``/bumper`` PointStamped.

The robot is that of :func:`tests.test_extract._pose_at` (1 m forward, bump at 3.5 s, turn left,
0.5 m); transducer *i* of 0–7 reads :func:`range_of` at 10 Hz, +inf for no echo.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from sonarcal.core.ring import pioneer3dx
from tests.test_extract import _pose_at

S = 10**9
T0 = 1_700_000_000 * S
FRONT = 8
READ_TIMES_S = [round(0.5 + 0.1 * k, 1) for k in range(66)]  # 0.5 … 7.0 s
ODOM_TIMES_S = [round(0.5 + 0.05 * k, 2) for k in range(131)]
CONTACT_S = 3.5
PRESSED_SEGMENT = 2  # of the 5 front bumpers, pressed from CONTACT_S on /RosAria/bumper_state
BUMPER_TYPE = "rosaria_phi/msg/BumperState"
BUMPER_DEF = "std_msgs/Header header\nbool[] front_bumpers\nbool[] rear_bumpers\n"
SONAR_ARRAY_TYPE = "p2os_msgs/msg/SonarArray"
SONAR_ARRAY_DEF = "std_msgs/Header header\nuint32 ranges_count\nfloat64[] ranges\n"
HEADER_DEF = "=" * 80 + "\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n"


def range_of(transducer: int, step: int) -> float:
    """Transducer ``transducer``'s reading at step ``step`` (m); +inf: no echo."""
    if transducer == 7 or (transducer == 0 and step % 3 == 0):
        return math.inf
    return 0.6 + 0.3 * transducer + 0.01 * step


def _ns(time_s: float) -> int:
    return T0 + round(time_s * S)


class _Messages:
    """Message builders over one typestore (ROS 1 headers get ``seq`` 0)."""

    def __init__(self, store: Any, ros1: bool) -> None:
        self.t = store.types
        self.ros1 = ros1

    def header(self, time_ns: int, frame: str) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=time_ns // S, nanosec=time_ns % S)
        extra = {"seq": 0} if self.ros1 else {}
        return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def odometry(self, time_s: float) -> Any:
        t = self.t
        x, y, yaw = _pose_at(time_s)
        v3 = t["geometry_msgs/msg/Vector3"]
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
            ),
        )
        twist = t["geometry_msgs/msg/Twist"](
            linear=v3(x=0.0, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=0.0)
        )
        return t["nav_msgs/msg/Odometry"](
            header=self.header(_ns(time_s), "odom"),
            child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )

    def contact(self) -> Any:
        point = self.t["geometry_msgs/msg/Point"](x=0.25, y=0.0, z=0.0)
        return self.t["geometry_msgs/msg/PointStamped"](
            header=self.header(_ns(CONTACT_S), "base_link"), point=point
        )


def ring_points(step: int) -> np.ndarray:
    """(16, 3) float32 RosAria points of one step: echo positions in the body frame, 5 m for no
    echo, the rear 8 at (0, 0, 0)."""
    ring = pioneer3dx()
    ranges = np.array([range_of(i, step) for i in range(FRONT)])
    ranges[np.isinf(ranges)] = 5.0
    points = np.zeros((16, 3), np.float32)
    points[:FRONT, :2] = ring.echo_points(np.concatenate([ranges, np.zeros(8)]))[:FRONT]
    return points


def write_ros2_ring(folder: Path) -> Path:
    """The drive as a rosbag2 folder: one Range topic per transducer (see the module docstring)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    m, t = _Messages(store, ros1=False), store.types
    ring = pioneer3dx()
    out: list[tuple[str, str, int, Any]] = []
    v3, quat = t["geometry_msgs/msg/Vector3"], t["geometry_msgs/msg/Quaternion"]
    mounts = []
    for i in range(FRONT):
        x, y, heading = ring.poses[i]
        mounts.append(
            t["geometry_msgs/msg/TransformStamped"](
                header=m.header(T0, "base_link"),
                child_frame_id=f"sonar_{i}",
                transform=t["geometry_msgs/msg/Transform"](
                    translation=v3(x=x, y=y, z=0.2),
                    rotation=quat(x=0.0, y=0.0, z=math.sin(heading / 2), w=math.cos(heading / 2)),
                ),
            )
        )
    tf = t["tf2_msgs/msg/TFMessage"](transforms=mounts)
    out.append(("/tf_static", "tf2_msgs/msg/TFMessage", T0, tf))
    out += [("/odom", "nav_msgs/msg/Odometry", _ns(s), m.odometry(s)) for s in ODOM_TIMES_S]
    for step, time_s in enumerate(READ_TIMES_S):
        for i in range(FRONT):
            reading = t["sensor_msgs/msg/Range"](
                header=m.header(_ns(time_s), f"sonar_{i}"),
                radiation_type=0,
                field_of_view=math.radians(30),
                min_range=0.1,
                max_range=5.0,
                range=range_of(i, step),
                variance=0.0,
            )
            out.append((f"/sonar/{i}", "sensor_msgs/msg/Range", _ns(time_s), reading))
    out.append(("/bumper", "geometry_msgs/msg/PointStamped", _ns(CONTACT_S), m.contact()))
    out.sort(key=lambda e: e[2])
    with Ros2Writer(folder, version=9) as writer:
        connections: dict[str, Any] = {}
        for topic, msgtype, time_ns, msg in out:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], time_ns, store.serialize_cdr(msg, msgtype))
    return folder


def _ros1_store() -> Any:
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(BUMPER_DEF, BUMPER_TYPE))
    store.register(get_types_from_msg(SONAR_ARRAY_DEF, SONAR_ARRAY_TYPE))
    return store


def _cloud2(m: _Messages, time_ns: int, points: np.ndarray) -> Any:
    field = m.t["sensor_msgs/msg/PointField"]
    fields = [field(name=a, offset=4 * k, datatype=7, count=1) for k, a in enumerate("xyz")]
    data = np.zeros((points.shape[0], 16), np.uint8)  # x, y, z and 4 bytes of padding
    data[:, :12] = points.astype("<f4").view(np.uint8).reshape(-1, 12)
    return m.t["sensor_msgs/msg/PointCloud2"](
        header=m.header(time_ns, "sonar"),
        height=1,
        width=points.shape[0],
        fields=fields,
        is_bigendian=False,
        point_step=16,
        row_step=16 * points.shape[0],
        data=data.reshape(-1),
        is_dense=True,
    )


def _ros1_messages(
    m: _Messages, empty_arrays: bool, contact: bool
) -> list[tuple[str, str, int, Any]]:
    t = m.t
    out: list[tuple[str, str, int, Any]] = [
        ("/RosAria/pose", "nav_msgs/msg/Odometry", _ns(s), m.odometry(s)) for s in ODOM_TIMES_S
    ]
    for step, time_s in enumerate(READ_TIMES_S):
        time_ns = _ns(time_s)
        points = ring_points(step)
        p32 = t["geometry_msgs/msg/Point32"]
        cloud = t["sensor_msgs/msg/PointCloud"](
            header=m.header(time_ns, "sonar"),
            points=[p32(x=float(x), y=float(y), z=float(z)) for x, y, z in points],
            channels=[],
        )
        out.append(("/RosAria/sonar", "sensor_msgs/msg/PointCloud", time_ns, cloud))
        out.append(
            (
                "/RosAria/sonar_pointcloud2",
                "sensor_msgs/msg/PointCloud2",
                time_ns,
                _cloud2(m, time_ns, points),
            )
        )
        ranges = np.array([range_of(i, step) for i in range(FRONT)])
        ranges[np.isinf(ranges)] = 5.0
        array = t[SONAR_ARRAY_TYPE](
            header=m.header(time_ns, "sonar"), ranges_count=FRONT, ranges=ranges
        )
        out.append(("/sonar", SONAR_ARRAY_TYPE, time_ns, array))
        if empty_arrays:  # p2os between ring cycles: an empty array, no reading
            empty = t[SONAR_ARRAY_TYPE](
                header=m.header(time_ns + S // 20, "sonar"), ranges_count=0, ranges=np.zeros(0)
            )
            out.append(("/sonar", SONAR_ARRAY_TYPE, time_ns + S // 20, empty))
        front = np.zeros(5, dtype=bool)
        front[PRESSED_SEGMENT] = CONTACT_S <= time_s <= CONTACT_S + 0.2  # held for 3 readings
        bumpers = t[BUMPER_TYPE](
            header=m.header(time_ns, ""), front_bumpers=front, rear_bumpers=np.zeros(5, dtype=bool)
        )
        out.append(("/RosAria/bumper_state", BUMPER_TYPE, time_ns, bumpers))
    if contact:
        out.append(("/bumper", "geometry_msgs/msg/PointStamped", _ns(CONTACT_S), m.contact()))
    out.sort(key=lambda e: e[2])
    return out


def write_rosaria_bag(path: Path, *, empty_arrays: bool = True, contact: bool = True) -> Path:
    """The drive as a RosAria-style ROS 1 bag (see the module docstring); without ``contact``
    the ``/bumper`` topic is there but holds no message."""
    store = _ros1_store()
    messages = _ros1_messages(_Messages(store, ros1=True), empty_arrays, contact)
    writer = Ros1Writer(path)
    writer.set_compression(Ros1Writer.CompressionFormat.LZ4)
    custom = {BUMPER_TYPE: BUMPER_DEF + HEADER_DEF, SONAR_ARRAY_TYPE: SONAR_ARRAY_DEF + HEADER_DEF}
    with writer:
        connections: dict[str, Any] = {}
        if not contact:
            writer.add_connection("/bumper", "geometry_msgs/msg/PointStamped", typestore=store)
        for topic, msgtype, time_ns, msg in messages:
            if topic not in connections:
                if msgtype in custom:
                    connections[topic] = writer.add_connection(
                        topic, msgtype, msgdef=custom[msgtype], md5sum="0" * 32
                    )
                else:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], time_ns, bytes(store.serialize_ros1(msg, msgtype)))
    return path


def write_ring_logs(folder: Path) -> dict[str, Path]:
    """The drive both ways in ``folder``: ``ros2`` (:func:`write_ros2_ring`) and ``bag``
    (:func:`write_rosaria_bag`)."""
    return {
        "ros2": write_ros2_ring(folder / "ros2"),
        "bag": write_rosaria_bag(folder / "pioneer.bag"),
    }
