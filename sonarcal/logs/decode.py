"""The range, odometry and static-transform streams of a log as numpy arrays (extract, convert).

Each function decodes one :class:`~sonarcal.logs.rosio.RawBatch` with the typestore of the file it
came from, so Humble and Jazzy layouts (and any other schema the file carries) decode alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from .rosio import RawBatch, decode_fields
from .tf import StaticTree

FloatArray = NDArray[np.float64]

RANGE_FIELDS = ("header.frame_id", "range", "min_range", "max_range", "field_of_view")
_POSE_FIELDS = (  # of a geometry_msgs/msg/Pose
    "position.x",
    "position.y",
    "orientation.x",
    "orientation.y",
    "orientation.z",
    "orientation.w",
)


@dataclass(frozen=True)
class RangeBatch:
    """Range messages: (k,) each; ``frame_id`` names the sensor of every reading."""

    time_ns: NDArray[np.int64]
    range_m: FloatArray
    min_range: FloatArray
    max_range: FloatArray
    field_of_view: FloatArray
    frame_id: NDArray[np.str_]

    def select(self, keep: NDArray[np.bool_] | NDArray[np.int64]) -> RangeBatch:
        """The rows ``keep`` picks."""
        return RangeBatch(
            self.time_ns[keep],
            self.range_m[keep],
            self.min_range[keep],
            self.max_range[keep],
            self.field_of_view[keep],
            self.frame_id[keep],
        )

    @staticmethod
    def concat(parts: list[RangeBatch]) -> RangeBatch:
        """The rows of ``parts`` (one or more) in time order (stable: ties keep part order)."""
        if len(parts) == 1:
            return parts[0]
        names = ("time_ns", "range_m", "min_range", "max_range", "field_of_view", "frame_id")
        joined = RangeBatch(*(np.concatenate([getattr(p, n) for p in parts]) for n in names))
        return joined.select(np.argsort(joined.time_ns, kind="stable"))


@dataclass(frozen=True)
class OdometryBatch:
    """Odometry messages: ``pose`` (k, 3) x, y, yaw of ``child_frame_id`` (k,) in the odom frame."""

    time_ns: NDArray[np.int64]
    pose: FloatArray
    child_frame_id: NDArray[np.str_]


def decode_ranges(batch: RawBatch, typestore: Any) -> RangeBatch:
    """The fields of ``sensor_msgs/msg/Range`` that sonarcal uses, as float64."""
    f = decode_fields(batch, typestore, RANGE_FIELDS)
    return RangeBatch(
        batch.log_time.astype(np.int64),
        f["range"].astype(np.float64),
        f["min_range"].astype(np.float64),
        f["max_range"].astype(np.float64),
        f["field_of_view"].astype(np.float64),
        f["header.frame_id"],
    )


def decode_planar_poses(
    batch: RawBatch, typestore: Any, pose: str, *extra: str
) -> tuple[FloatArray, dict[str, np.ndarray]]:
    """(k, 3) x, y, yaw (from the quaternion) of the ``geometry_msgs/msg/Pose`` at field path
    ``pose`` (e.g. ``"pose.pose"`` of an Odometry) of each message, and the ``extra`` fields."""
    f = decode_fields(batch, typestore, [*(f"{pose}.{name}" for name in _POSE_FIELDS), *extra])
    x, y, qx, qy, qz, qw = (f[f"{pose}.{name}"].astype(np.float64) for name in _POSE_FIELDS)
    return np.column_stack([x, y, se2.yaw_from_quaternion(qx, qy, qz, qw)]), f


def decode_odometry(batch: RawBatch, typestore: Any) -> OdometryBatch:
    """Planar poses of ``nav_msgs/msg/Odometry`` (yaw from the quaternion)."""
    pose, f = decode_planar_poses(batch, typestore, "pose.pose", "child_frame_id")
    return OdometryBatch(batch.log_time.astype(np.int64), pose, f["child_frame_id"])


def add_static_transforms(tree: StaticTree, messages: list[Any], *, on_tf: bool = False) -> None:
    """Add every transform of decoded ``tf2_msgs/msg/TFMessage`` messages to ``tree``.

    ``on_tf``: they came on ``/tf`` (static only while constant, :meth:`StaticTree.add_tf`).
    """
    for message in messages:
        for tf in message.transforms:
            t, q = tf.transform.translation, tf.transform.rotation
            yaw = float(se2.yaw_from_quaternion(q.x, q.y, q.z, q.w))
            add = tree.add_tf if on_tf else tree.add
            add(tf.header.frame_id, tf.child_frame_id, np.array([t.x, t.y, yaw]))


@dataclass
class RangeFilter:
    """REP 117 validity of readings, with the counts of what was dropped or changed.

    ``+inf`` (no echo) and ``-inf`` (too close) are valid; NaN and finite values outside
    ``[min_range, max_range]`` are dropped; with ``max_is_no_echo`` a reading equal to
    ``max_range`` becomes ``+inf``.
    """

    max_is_no_echo: bool = False
    nan: int = 0
    out_of_limits: int = 0
    max_as_no_echo: int = 0
    no_echo: int = 0
    too_close: int = 0
    reversed_limits: int = 0  # readings whose message gives min_range > max_range

    def apply(self, ranges: RangeBatch) -> tuple[NDArray[np.bool_], FloatArray]:
        """``(valid, ranges)``: which readings to keep, and their ranges after the mapping."""
        r = ranges.range_m.copy()
        if self.max_is_no_echo:
            at_max = r == ranges.max_range  # both came from float32 fields: exact
            self.max_as_no_echo += int(np.count_nonzero(at_max))
            r[at_max] = np.inf
        nan = np.isnan(r)
        finite = np.isfinite(r)
        outside = finite & ((r < ranges.min_range) | (r > ranges.max_range))
        self.nan += int(np.count_nonzero(nan))
        self.out_of_limits += int(np.count_nonzero(outside))
        self.no_echo += int(np.count_nonzero(r == np.inf))
        self.too_close += int(np.count_nonzero(r == -np.inf))
        self.reversed_limits += int(np.count_nonzero(ranges.min_range > ranges.max_range))
        return ~(nan | outside), r
