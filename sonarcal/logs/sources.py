"""Range sources: every topic that carries sonar readings, decoded into one reading per transducer.

A source turns one :class:`~sonarcal.logs.rosio.RawBatch` into a
:class:`~sonarcal.logs.decode.RangeBatch` whose rows are single transducer readings, each with
the frame of its transducer:

- ``sensor_msgs/msg/Range``: one reading per message, in the message's ``header.frame_id``;
- ``sensor_msgs/msg/PointCloud`` and ``PointCloud2`` rings (RosAria): point *i* is transducer
  *i*'s echo in the cloud's frame (the robot's; a frame without a transform is the body); its
  range is the distance from transducer *i*'s position in the ring geometry; a point at
  (0, 0, 0) is no reading (dropped, counted as empty); at or beyond the ring's ``no_echo_range``
  it is no echo (``+inf``); points past the ring's last transducer must be (0, 0, 0) (RosAria
  sends 16 for a robot with only the front 8 fitted);
- ``p2os_msgs/msg/SonarArray``: ``ranges[i]`` (m) is transducer *i*'s reading, ``+inf`` at or
  beyond ``no_echo_range``; an empty array is no reading (counted), not an error.

Ring readings are in frame ``sonar_<i>`` (:func:`~sonarcal.core.ring.transducer_frame`) and take
the ring's cone and limits.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from ..core.ring import ECHO_TOLERANCE, Ring, transducer_frame
from ..errors import LogError
from .decode import RangeBatch, decode_ranges
from .rosio import RawBatch, decode_fields
from .topics import POINTCLOUD_TYPE, RANGE_TYPE, RING_TYPES, SONAR_ARRAY_TYPE

FloatArray = NDArray[np.float64]
FramePose = Callable[[str], FloatArray | None]  # a frame's pose (3,) in the body, None if unknown
SUPPORTED = (RANGE_TYPE, *RING_TYPES)
_PC2_FLOAT = {7: "f4", 8: "f8"}  # sensor_msgs/PointField FLOAT32, FLOAT64


@dataclass
class RangeSource:
    """One range topic of one log (see the module docstring).

    ``empty``: transducer slots without a reading, by frame (``(0, 0, 0)`` points);
    ``empty_messages``: SonarArray messages without ranges; ``unplaced``: cloud frames without a
    transform, taken as the body.
    """

    topic: str
    msgtype: str
    typestore: Any
    ring: Ring | None = None
    empty: dict[str, int] = field(default_factory=dict)
    empty_messages: int = 0
    unplaced: set[str] = field(default_factory=set)

    def decode(self, batch: RawBatch, frame_pose: FramePose) -> RangeBatch:
        """One row per transducer reading of the batch's messages, in message order."""
        if self.msgtype == RANGE_TYPE:
            return decode_ranges(batch, self.typestore)
        if self.msgtype == SONAR_ARRAY_TYPE:
            return self._rows(batch, self._array_ranges(batch))
        return self._rows(batch, self._cloud_ranges(batch, frame_pose))

    def counts(self, batch: RawBatch) -> NDArray[np.int64]:
        """(k,) the readings in each message of the batch, without a ring's geometry: a Range
        message is one, a SonarArray its ranges, a cloud its points other than (0, 0, 0)."""
        if self.msgtype == RANGE_TYPE:
            return np.ones(len(batch), dtype=np.int64)
        if self.msgtype == SONAR_ARRAY_TYPE:
            ranges = decode_fields(batch, self.typestore, ("ranges",))["ranges"]
            return np.asarray([len(r) for r in ranges], dtype=np.int64)
        f = decode_fields(batch, self.typestore, _cloud_fields(self.msgtype))
        messages = [{k: v[i] for k, v in f.items()} for i in range(len(batch))]
        points = [_cloud_points(self.msgtype, m).any(axis=1) for m in messages]
        return np.asarray([int(np.count_nonzero(p)) for p in points], dtype=np.int64)

    def _ring(self) -> Ring:
        assert self.ring is not None  # open_source gives every ring type a ring
        return self.ring

    def _array_ranges(self, batch: RawBatch) -> list[FloatArray]:
        ranges = decode_fields(batch, self.typestore, ("ranges",))["ranges"]
        out = [np.asarray(r, dtype=np.float64) for r in ranges]
        self.empty_messages += sum(r.size == 0 for r in out)
        no_echo = self._ring().no_echo_range - ECHO_TOLERANCE
        return [np.where(r >= no_echo, np.inf, r) for r in out]

    def _cloud_ranges(self, batch: RawBatch, frame_pose: FramePose) -> list[FloatArray]:
        """Per message (t,) ranges, NaN where a point is (0, 0, 0)."""
        f = decode_fields(batch, self.typestore, ("header.frame_id", *_cloud_fields(self.msgtype)))
        out = []
        for i, frame in enumerate(f["header.frame_id"].tolist()):
            points = _cloud_points(self.msgtype, {k: v[i] for k, v in f.items()})
            used = np.flatnonzero(points.any(axis=1))
            self._check_count(int(used[-1]) + 1 if used.size else 0)
            points = points[: len(self._ring())]  # beyond the ring: only (0, 0, 0) points
            empty = ~points.any(axis=1)
            pose = frame_pose(frame)
            if pose is None:
                self.unplaced.add(frame)
                pose = np.zeros(3)
            body = se2.transform_points(pose, points[:, :2])
            ranges = self._ring().ranges_from_points(body[None])[0]
            ranges[empty] = np.nan
            for j in np.flatnonzero(empty).tolist():
                name = transducer_frame(int(self._ring().ids[j]))
                self.empty[name] = self.empty.get(name, 0) + 1
            out.append(ranges)
        return out

    def _check_count(self, readings: int) -> None:
        """Refuse a message with more readings than the ring has transducers."""
        ring = self._ring()
        if readings > len(ring):
            raise LogError(
                f"{self.topic}: a message has {readings} readings but ring {ring.name} has "
                f"{len(ring)} transducers; give the right one with --ring NAME|FILE.toml"
            )

    def _rows(self, batch: RawBatch, per_message: list[FloatArray]) -> RangeBatch:
        """Flatten per-message (t_i,) ranges (NaN: no reading, dropped) into transducer rows."""
        ring = self._ring()
        counts = np.asarray([r.size for r in per_message], dtype=np.int64)
        self._check_count(int(counts.max(initial=0)))
        ranges = np.concatenate([np.zeros(0), *per_message])
        slot = np.concatenate([np.zeros(0, np.int64), *(np.arange(c) for c in counts)])
        time_ns = np.repeat(batch.log_time.astype(np.int64), counts)
        keep = ~np.isnan(ranges)
        frames = np.asarray([transducer_frame(int(i)) for i in ring.ids], dtype=str)
        n = int(np.count_nonzero(keep))
        return RangeBatch(
            time_ns[keep],
            ranges[keep],
            np.full(n, ring.min_range),
            np.full(n, ring.max_range),
            np.full(n, ring.field_of_view),
            frames[slot[keep]] if n else np.zeros(0, dtype=str),
        )


def _cloud_fields(msgtype: str) -> tuple[str, ...]:
    if msgtype == POINTCLOUD_TYPE:
        return ("points",)
    return ("fields", "point_step", "is_bigendian", "data", "width", "height")


def _cloud_points(msgtype: str, message: dict[str, Any]) -> FloatArray:
    """(t, 3) x, y, z of one PointCloud or PointCloud2 message, in its frame (m)."""
    if msgtype == POINTCLOUD_TYPE:
        return np.asarray([[p.x, p.y, p.z] for p in message["points"]], dtype=np.float64).reshape(
            -1, 3
        )
    offsets = {f.name: (f.offset, f.datatype) for f in message["fields"]}
    if not {"x", "y", "z"} <= set(offsets) or any(offsets[a][1] not in _PC2_FLOAT for a in "xyz"):
        raise LogError("a PointCloud2 ring needs float x, y and z fields")
    order = ">" if message["is_bigendian"] else "<"
    dtype = np.dtype(
        {
            "names": list("xyz"),
            "formats": [order + _PC2_FLOAT[offsets[a][1]] for a in "xyz"],
            "offsets": [offsets[a][0] for a in "xyz"],
            "itemsize": int(message["point_step"]),
        }
    )
    n = int(message["width"]) * int(message["height"])
    raw = np.frombuffer(np.asarray(message["data"], dtype=np.uint8).tobytes(), dtype, count=n)
    return np.column_stack([raw[a].astype(np.float64) for a in "xyz"])


def check_source_type(topic: str, msgtype: str) -> None:
    """Refuse a topic whose type is no range source, naming the supported ones."""
    if msgtype not in SUPPORTED:
        raise LogError(
            f"{topic} is {msgtype}, not a range source; supported: {', '.join(SUPPORTED)}"
        )
