"""Each supported bumper type becomes the right collision events."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import get_types_from_msg

from sonarcal.errors import LogError
from sonarcal.logs.contacts import ContactInterpreter, check_contact_type
from tests.robot_msgs import robot_typestore

TS = robot_typestore()
T = TS.types


def _header(frame: str = "base_link") -> object:
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=frame
    )


def _resolver(frames: dict[str, tuple[float, float, float]]):  # type: ignore[no-untyped-def]
    def resolve(frame: str) -> np.ndarray | None:
        return None if frame not in frames else np.asarray(frames[frame], float)

    return resolve


def test_point_stamped_in_another_frame_is_moved_into_the_body_frame() -> None:
    interpreter = ContactInterpreter(
        "geometry_msgs/msg/PointStamped",
        _resolver({"base_link": (0, 0, 0), "bumper": (0.1, 0.0, np.pi / 2)}),
    )
    point = T["geometry_msgs/msg/Point"]
    msgs = [
        T["geometry_msgs/msg/PointStamped"](
            header=_header("bumper"), point=point(x=0.2, y=0.0, z=0.0)
        ),
        T["geometry_msgs/msg/PointStamped"](
            header=_header("base_link"), point=point(x=0.0, y=0.25, z=0.0)
        ),
    ]
    events = interpreter.events([5, 9], msgs)
    assert events.time_ns.tolist() == [5, 9]
    np.testing.assert_allclose(events.point_body, [[0.1, 0.2], [0.0, 0.25]], atol=1e-12)


def test_bool_takes_the_rising_edge_only() -> None:
    interpreter = ContactInterpreter("std_msgs/msg/Bool", _resolver({}))
    values = [False, True, True, False, True]
    events = interpreter.events(list(range(5)), [T["std_msgs/msg/Bool"](data=v) for v in values])
    assert events.time_ns.tolist() == [1, 4]
    assert np.isnan(events.point_body).all()
    assert np.isnan(events.bearing).all()


def test_hazard_vector_rising_edge_of_bumps_with_zone_bearings() -> None:
    interpreter = ContactInterpreter("irobot_create_msgs/msg/HazardDetectionVector", _resolver({}))
    hazard = T["irobot_create_msgs/msg/HazardDetection"]
    vector = T["irobot_create_msgs/msg/HazardDetectionVector"]

    def msg(*detections: tuple[str, int]) -> object:
        return vector(
            header=_header(), detections=[hazard(header=_header(f), type=k) for f, k in detections]
        )

    msgs = [
        msg(("cliff_front_left", 2)),  # a cliff is not a bump
        msg(("bump_front_left", 1), ("bump_left", 1)),
        msg(("bump_front_left", 1)),  # still pressed: no new event
        msg(),
        msg(("bump_front_right", 1)),
    ]
    events = interpreter.events(list(range(5)), msgs)
    assert events.time_ns.tolist() == [1, 4]
    np.testing.assert_allclose(np.rad2deg(events.bearing), [45.0, -30.0], atol=1e-9)


def test_hazard_frames_from_tf_take_precedence_over_zone_names() -> None:
    interpreter = ContactInterpreter(
        "irobot_create_msgs/msg/HazardDetectionVector",
        _resolver({"bump_front_left": (0.0, 0.17, 0.0)}),
    )
    hazard = T["irobot_create_msgs/msg/HazardDetection"]
    msg = T["irobot_create_msgs/msg/HazardDetectionVector"](
        header=_header(), detections=[hazard(header=_header("bump_front_left"), type=1)]
    )
    events = interpreter.events([3], [msg])
    np.testing.assert_allclose(events.bearing, [np.pi / 2])


def test_kobuki_pressed_events_with_sector_bearings() -> None:
    interpreter = ContactInterpreter("kobuki_ros_interfaces/msg/BumperEvent", _resolver({}))
    event = T["kobuki_ros_interfaces/msg/BumperEvent"]
    msgs = [
        event(bumper=0, state=1),
        event(bumper=0, state=0),
        event(bumper=2, state=1),
        event(bumper=1, state=1),
    ]
    events = interpreter.events([0, 1, 2, 3], msgs)
    assert events.time_ns.tolist() == [0, 2, 3]
    np.testing.assert_allclose(np.rad2deg(events.bearing), [45.0, -45.0, 0.0])


def test_gazebo_contacts_rising_edge_and_position_in_a_known_frame() -> None:
    interpreter = ContactInterpreter(
        "gazebo_msgs/msg/ContactsState", _resolver({"base_link": (0, 0, 0)})
    )
    v3 = T["geometry_msgs/msg/Vector3"]
    wrench = T["geometry_msgs/msg/Wrench"](
        force=v3(x=0.0, y=0.0, z=0.0), torque=v3(x=0.0, y=0.0, z=0.0)
    )
    state = T["gazebo_msgs/msg/ContactState"](
        info="",
        collision1_name="a",
        collision2_name="b",
        wrenches=[],
        total_wrench=wrench,
        contact_positions=[v3(x=0.25, y=0.0, z=0.0)],
        contact_normals=[],
        depths=np.zeros(0),
    )
    contacts = T["gazebo_msgs/msg/ContactsState"]
    msgs = [
        contacts(header=_header(), states=[]),
        contacts(header=_header(), states=[state]),
        contacts(header=_header(), states=[state]),
    ]
    events = interpreter.events([0, 1, 2], msgs)
    assert events.time_ns.tolist() == [1]
    np.testing.assert_allclose(events.point_body, [[0.25, 0.0]])


def test_an_unsupported_type_is_refused_with_the_supported_list() -> None:
    with pytest.raises(
        LogError, match=r"sensor_msgs/msg/Imu.*supported types: geometry_msgs/msg/PointStamped"
    ):
        check_contact_type("/imu", "sensor_msgs/msg/Imu")


def test_a_bumper_ring_is_placed_by_the_ring_file_segments() -> None:
    """RosAria's BumperState: one event per press, at the mean bearing of the pressed segments."""
    custom = "std_msgs/Header header\nbool[] front_bumpers\nbool[] rear_bumpers\n"
    store = robot_typestore()
    store.register(get_types_from_msg(custom, "rosaria_phi/msg/BumperState"))
    state = store.types["rosaria_phi/msg/BumperState"]

    def message(front: list[int], rear: list[int] | None = None) -> object:
        return state(
            header=_header(""),
            front_bumpers=np.array([i in front for i in range(5)]),
            rear_bumpers=np.array([i in (rear or []) for i in range(5)]),
        )

    segments = {"front_bumpers": np.radians([60.0, 30.0, 0.0, -30.0, -60.0])}
    placed = ContactInterpreter("rosaria_phi/msg/BumperState", _resolver({}), segments)
    messages = [message([]), message([0, 1]), message([0, 1, 2]), message([]), message([], [3])]
    events = placed.events(list(range(5)), messages)
    assert events.time_ns.tolist() == [1, 4]  # the press held over 2 messages is one event
    assert np.degrees(events.bearing[0]) == pytest.approx(45.0)
    assert np.isnan(events.bearing[1])  # the ring file places no rear segment
    unplaced = ContactInterpreter("rosaria/msg/BumperState", _resolver({}))
    assert np.isnan(unplaced.events([0], [message([2])]).bearing).all()  # direction of motion
