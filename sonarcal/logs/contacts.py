"""What a bumper message means: collision events from the contact types robots publish.

Recognised by schema name (SPEC "extract"); each decoded message becomes zero or one event:

- ``geometry_msgs/msg/PointStamped``: every message; the point, in its ``header.frame_id``;
- ``std_msgs/msg/Bool``: the rising edge of ``data``; direction of motion;
- ``irobot_create_msgs/msg/HazardDetectionVector``: the rising edge of any BUMP (type 1)
  detection; the mean bearing of the detections' frames (from ``/tf_static``, else the Create 3
  zone names);
- ``kobuki_ros_interfaces/msg/BumperEvent``: ``state == PRESSED``; LEFT +45°, CENTER 0°, RIGHT −45°;
- ``gazebo_msgs/msg/ContactsState``: the rising edge of non-empty ``states``; the first contact
  position when its frame is known, else the direction of motion;
- ``rosaria_phi/msg/BumperState``, ``rosaria/msg/BumperState`` (RosAria: ``bool[] front_bumpers``,
  ``bool[] rear_bumpers``): the rising edge of any segment pressed; the mean bearing of the pressed
  segments that the ring file's ``[bumpers]`` places (:class:`~sonarcal.core.ring.Ring`), else the
  direction of motion.

Events without a point are placed on the perimeter by
:class:`~sonarcal.labels.segmentation.SampleBuilder`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.records import Contacts
from ..core.ring import BUMPER_FIELDS
from ..errors import LogError
from .topics import BUMPER_STATE_TYPES, POINT_TYPE

FrameResolver = Callable[[str], NDArray[np.float64] | None]  # frame → its pose in the body frame

BUMP = 1  # irobot_create_msgs/msg/HazardDetection.BUMP
KOBUKI_PRESSED = 1
KOBUKI_BEARINGS = {0: np.pi / 4, 1: 0.0, 2: -np.pi / 4}  # LEFT, CENTER, RIGHT
CREATE3_BEARINGS = {  # iRobot Create 3 bump zones when /tf_static lacks their frames
    "bump_left": np.deg2rad(60.0),
    "bump_front_left": np.deg2rad(30.0),
    "bump_front_center": 0.0,
    "bump_right": np.deg2rad(-60.0),
    "bump_front_right": np.deg2rad(-30.0),
}

SUPPORTED = (
    POINT_TYPE,
    "std_msgs/msg/Bool",
    "irobot_create_msgs/msg/HazardDetectionVector",
    "kobuki_ros_interfaces/msg/BumperEvent",
    "gazebo_msgs/msg/ContactsState",
    *BUMPER_STATE_TYPES,
)


def check_contact_type(topic: str, msgtype: str) -> None:
    """Refuse a contact topic of a type sonarcal cannot interpret."""
    if msgtype not in SUPPORTED:
        raise LogError(
            f"contact topic {topic} has type {msgtype}; supported types: {', '.join(SUPPORTED)}"
        )


def _bearing_of(frame: str, resolve: FrameResolver) -> float:
    pose = resolve(frame)
    if pose is not None and np.hypot(pose[0], pose[1]) > 1e-6:
        return float(np.arctan2(pose[1], pose[0]))
    for suffix, bearing in CREATE3_BEARINGS.items():
        if frame.lstrip("/").endswith(suffix):
            return float(bearing)
    return float("nan")


def _mean_bearing(angles: NDArray[np.float64]) -> float:
    """Circular mean (rad) of ``angles``; NaN when there are none."""
    angles = angles[np.isfinite(angles)]
    if angles.size == 0:
        return float("nan")
    return float(np.arctan2(np.sin(angles).mean(), np.cos(angles).mean()))


def _point_in_body(pose: NDArray[np.float64] | None, x: float, y: float) -> NDArray[np.float64]:
    """A point of a frame at ``pose`` (3,) in the body frame (NaN when the pose is unknown)."""
    if pose is None:
        return np.array([np.nan, np.nan])
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.array([pose[0] + c * x - s * y, pose[1] + s * x + c * y])


class ContactInterpreter:
    """Turns decoded contact messages of one type into :class:`Contacts`, keeping edge state.

    Args:
        msgtype: the topic's schema name (one of :data:`SUPPORTED`).
        resolve: pose of a frame in the body frame (None if unknown).
        segments: per bool-array field of a segment type, each segment's bearing (rad): the
            ring's ``bumpers``.
    """

    def __init__(
        self,
        msgtype: str,
        resolve: FrameResolver,
        segments: Mapping[str, NDArray[np.float64]] | None = None,
    ):
        self.msgtype = msgtype
        self.resolve = resolve
        self.segments = dict(segments or {})
        self._pressed = False  # for rising-edge types
        self.unknown_frames: dict[str, int] = {}  # frame -> contact points no transform placed

    def events(self, time_ns: Sequence[int], messages: Sequence[Any]) -> Contacts:
        """Events of messages received at ``time_ns`` (in order)."""
        times: list[int] = []
        points: list[NDArray[np.float64]] = []
        bearings: list[float] = []
        for t, msg in zip(time_ns, messages, strict=True):
            event = self._event(msg)
            if event is not None:
                times.append(int(t))
                points.append(event[0])
                bearings.append(event[1])
        return Contacts(
            np.asarray(times, dtype=np.int64),
            np.asarray(points, dtype=np.float64).reshape(-1, 2),
            np.asarray(bearings, dtype=np.float64),
        )

    def _rising(self, pressed: bool) -> bool:
        rising = pressed and not self._pressed
        self._pressed = pressed
        return rising

    def _event(self, msg: Any) -> tuple[NDArray[np.float64], float] | None:
        nowhere = np.array([np.nan, np.nan])
        kind = self.msgtype
        if kind == POINT_TYPE:
            return self._placed(msg.header.frame_id, msg.point.x, msg.point.y), float("nan")
        if kind == "std_msgs/msg/Bool":
            return (nowhere, float("nan")) if self._rising(bool(msg.data)) else None
        if kind == "irobot_create_msgs/msg/HazardDetectionVector":
            bumps = [d for d in msg.detections if int(d.type) == BUMP]
            if not self._rising(bool(bumps)):
                return None
            angles = np.array([_bearing_of(d.header.frame_id, self.resolve) for d in bumps])
            return nowhere, _mean_bearing(angles)
        if kind == "kobuki_ros_interfaces/msg/BumperEvent":
            if int(msg.state) != KOBUKI_PRESSED:
                return None
            return nowhere, float(KOBUKI_BEARINGS.get(int(msg.bumper), np.nan))
        if kind == "gazebo_msgs/msg/ContactsState":
            states = list(msg.states)
            if not self._rising(bool(states)):
                return None
            positions = list(states[0].contact_positions)
            if positions:
                point = self._placed(msg.header.frame_id, positions[0].x, positions[0].y)
                return point, float("nan")
            return nowhere, float("nan")
        if kind in BUMPER_STATE_TYPES:
            return self._segment_event(msg)
        raise LogError(f"unsupported contact type {kind}")  # check_contact_type guards this

    def _placed(self, frame: str, x: float, y: float) -> NDArray[np.float64]:
        """A contact point in the body frame (NaN, counted in :attr:`unknown_frames`, when no
        transform places ``frame``)."""
        pose = self.resolve(frame)
        if pose is None:
            self.unknown_frames[frame] = self.unknown_frames.get(frame, 0) + 1
        return _point_in_body(pose, x, y)

    def _segment_event(self, msg: Any) -> tuple[NDArray[np.float64], float] | None:
        """A bumper ring's rising edge, at the mean bearing of the pressed segments it places."""
        angles: list[float] = []
        pressed_any = False
        for name in BUMPER_FIELDS:
            pressed = np.flatnonzero(np.asarray(getattr(msg, name), dtype=bool))
            pressed_any |= pressed.size > 0
            bearings = self.segments.get(name, np.zeros(0))
            angles.extend(bearings[pressed[pressed < bearings.shape[0]]].tolist())
        if not self._rising(pressed_any):
            return None
        return np.array([np.nan, np.nan]), _mean_bearing(np.asarray(angles, dtype=np.float64))
