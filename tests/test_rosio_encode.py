"""Batch CDR encoding must equal rosbags' serialiser byte for byte, for any values and strings."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from sonarcal.logs.rosio.cdr.encode import BatchEncoder, yaw_quaternion

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types
frame = st.text(
    alphabet=st.characters(codec="ascii", min_codepoint=33, max_codepoint=126), max_size=12
)
finite = st.floats(allow_nan=False, allow_infinity=False, width=32)


def _header(sec: int, nsec: int, frame_id: str) -> object:
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id
    )


@settings(max_examples=40, deadline=None)
@given(frame, frame, st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=5))
def test_odometry_batch_equals_rosbags(parent: str, child: str, poses: list) -> None:
    xyz = np.array(poses, dtype=np.float64)
    k = len(poses)
    qz, qw = yaw_quaternion(xyz[:, 2])
    encoder = BatchEncoder(
        TYPESTORE,
        "nav_msgs/msg/Odometry",
        strings={"header.frame_id": parent, "child_frame_id": child},
        constants={"pose.covariance": np.arange(36.0)},
    )
    stamps = np.arange(k, dtype=np.int64)
    got = encoder.encode(
        k,
        {
            "header.stamp.sec": stamps,
            "header.stamp.nanosec": stamps * 7,
            "pose.pose.position.x": xyz[:, 0],
            "pose.pose.position.y": xyz[:, 1],
            "pose.pose.orientation.z": qz,
            "pose.pose.orientation.w": qw,
            "twist.twist.angular.z": xyz[:, 2],
        },
    )
    point, vector3 = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Vector3"]
    for i in range(k):
        msg = T["nav_msgs/msg/Odometry"](
            header=_header(i, i * 7, parent),
            child_frame_id=child,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](
                    position=point(x=xyz[i, 0], y=xyz[i, 1], z=0.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=qz[i], w=qw[i]),
                ),
                covariance=np.arange(36.0),
            ),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](
                    linear=vector3(x=0.0, y=0.0, z=0.0), angular=vector3(x=0.0, y=0.0, z=xyz[i, 2])
                ),
                covariance=np.zeros(36),
            ),
        )
        assert got[i] == bytes(TYPESTORE.serialize_cdr(msg, "nav_msgs/msg/Odometry"))


@settings(max_examples=30, deadline=None)
@given(frame, frame, finite, finite)
def test_tf_message_with_one_transform_equals_rosbags(
    parent: str, child: str, x: float, yaw: float
) -> None:
    qz, qw = yaw_quaternion(np.array([yaw]))
    encoder = BatchEncoder(
        TYPESTORE,
        "tf2_msgs/msg/TFMessage",
        strings={"transforms.0.header.frame_id": parent, "transforms.0.child_frame_id": child},
        sequences={"transforms": 1},
    )
    got = encoder.encode(
        1,
        {
            "transforms.0.header.stamp.sec": 3,
            "transforms.0.transform.translation.x": x,
            "transforms.0.transform.rotation.z": qz,
            "transforms.0.transform.rotation.w": qw,
        },
    )
    vector3 = T["geometry_msgs/msg/Vector3"]
    tf = T["geometry_msgs/msg/TransformStamped"](
        header=_header(3, 0, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=vector3(x=x, y=0.0, z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=qz[0], w=qw[0]),
        ),
    )
    expected = TYPESTORE.serialize_cdr(
        T["tf2_msgs/msg/TFMessage"](transforms=[tf]), "tf2_msgs/msg/TFMessage"
    )
    assert got[0] == bytes(expected)


@settings(max_examples=30, deadline=None)
@given(frame, st.integers(0, 1), finite, finite)
def test_range_equals_rosbags(frame_id: str, kind: int, fov: float, value: float) -> None:
    encoder = BatchEncoder(
        TYPESTORE, "sensor_msgs/msg/Range", strings={"header.frame_id": frame_id}
    )
    got = encoder.encode(
        1, {"radiation_type": kind, "field_of_view": fov, "range": value, "max_range": 5.0}
    )
    msg = T["sensor_msgs/msg/Range"](
        header=_header(0, 0, frame_id),
        radiation_type=kind,
        field_of_view=fov,
        min_range=0.0,
        max_range=5.0,
        range=value,
        variance=0.0,
    )
    assert got[0] == bytes(TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/Range"))


def test_occupancy_grid_with_data_sequence_equals_rosbags() -> None:
    data = np.array([-1, 0, 100, 50, 7, 0], dtype=np.int8)
    encoder = BatchEncoder(
        TYPESTORE,
        "nav_msgs/msg/OccupancyGrid",
        strings={"header.frame_id": "map"},
        sequences={"data": 6},
    )
    got = encoder.encode(
        1,
        {
            "info.resolution": 0.25,
            "info.width": 3,
            "info.height": 2,
            "info.origin.position.x": -1.5,
            "info.origin.orientation.w": 1.0,
            "data": data[np.newaxis, :],
        },
    )
    pose = T["geometry_msgs/msg/Pose"]
    msg = T["nav_msgs/msg/OccupancyGrid"](
        header=_header(0, 0, "map"),
        info=T["nav_msgs/msg/MapMetaData"](
            map_load_time=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
            resolution=0.25,
            width=3,
            height=2,
            origin=pose(
                position=T["geometry_msgs/msg/Point"](x=-1.5, y=0.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
        ),
        data=data,
    )
    assert got[0] == bytes(TYPESTORE.serialize_cdr(msg, "nav_msgs/msg/OccupancyGrid"))
