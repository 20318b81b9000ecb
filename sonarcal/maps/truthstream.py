"""The ground truth of a simulated log, as ``convert`` reads it: copied through and remembered.

``/ground_truth/map`` (``nav_msgs/msg/OccupancyGrid``, once per world) and ``/ground_truth/pose``
(``geometry_msgs/msg/PoseStamped``, the body's true pose in ``map``; at most one per ``/tf``
period) are copied to the grids file unchanged, so it can be compared with the truth on its own.
The maps are kept (distinct ones) and the poses give ``map_from_odom`` — the odom frame's pose
in ``map`` from the first converted reading that has a true pose, ``T_map_body · T_odom_body⁻¹``
— and the odometry's drift from the truth at every later reading.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from ..logs.decode import decode_planar_poses
from ..logs.poses import PoseTrack
from ..logs.rosio import LogFile, RawBatch
from ..logs.topics import TRUE_MAP_TOPIC, TRUE_POSE_TOPIC
from .gridswriter import Decimator, GridsWriter
from .truth import TruthMap

FloatArray = NDArray[np.float64]


@dataclass
class _Decoders:
    decimator: Decimator
    map: Callable[[bytes], Any] | None = None
    pose_store: Any | None = None


@dataclass
class TruthStream:
    """Ground truth seen so far, over every input of a run."""

    maps: list[TruthMap] = field(default_factory=list)
    track: PoseTrack = field(default_factory=lambda: PoseTrack(max_gap_s=1.0))
    map_from_odom: FloatArray | None = None
    position_error: list[float] = field(default_factory=list)
    heading_error: list[float] = field(default_factory=list)

    @staticmethod
    def decoders(log: LogFile, topics: Sequence[str], decimator: Decimator) -> _Decoders:
        """How to decode this log's ground-truth topics (those among ``topics``); the poses are
        copied to the output as ``decimator`` keeps them."""
        out = _Decoders(decimator)
        if TRUE_MAP_TOPIC in topics:
            out.map = log.decoder(TRUE_MAP_TOPIC)
        if TRUE_POSE_TOPIC in topics:
            out.pose_store = log.typestore_for(TRUE_POSE_TOPIC)
        return out

    def add(self, batches: dict[str, RawBatch], grids: GridsWriter, decoders: _Decoders) -> None:
        """Copy a window's ground truth to the output and remember it."""
        if TRUE_MAP_TOPIC in batches and decoders.map is not None:
            batch = batches[TRUE_MAP_TOPIC]
            payloads = batch.payloads()
            grids.raw(TRUE_MAP_TOPIC, batch.log_time, payloads)
            for payload in payloads:
                truth = TruthMap.from_message(decoders.map(payload))
                if not any(truth.same_as(m) for m in self.maps):
                    self.maps.append(truth)
        if TRUE_POSE_TOPIC in batches and decoders.pose_store is not None:
            batch = batches[TRUE_POSE_TOPIC]
            keep = decoders.decimator.keep(batch.log_time)
            payloads = batch.payloads()
            grids.raw(
                TRUE_POSE_TOPIC,
                batch.log_time[keep],
                [p for p, k in zip(payloads, keep.tolist(), strict=True) if k],
            )
            pose, _ = decode_planar_poses(batch, decoders.pose_store, "pose")
            self.track.append(batch.log_time.astype(np.int64), pose)

    def observe(self, time_ns: NDArray[np.int64], pose_odom: FloatArray) -> None:
        """Converted readings at ``time_ns`` (k,) and their odometry poses (k, 3)."""
        horizon = self.track.horizon
        if horizon is None or time_ns.size == 0:
            return
        true, ok = self.track.at(time_ns)
        ok &= time_ns <= horizon
        if ok.any():
            if self.map_from_odom is None:
                j = int(np.argmax(ok))
                self.map_from_odom = se2.compose(true[j], se2.invert(pose_odom[j]))
            estimate = se2.compose(self.map_from_odom, pose_odom[ok])
            self.position_error += np.hypot(*(estimate[:, :2] - true[ok, :2]).T).tolist()
            self.heading_error += np.abs(se2.wrap_angle(estimate[:, 2] - true[ok, 2])).tolist()
        self.track.trim(int(time_ns[-1]))

    def drift(self) -> OdometryDrift | None:
        """Odometry drift at the readings (None before any reading with a true pose)."""
        if not self.position_error:
            return None
        return OdometryDrift(
            len(self.position_error),
            self.position_error[-1],
            max(self.position_error),
            float(np.mean(self.position_error)),
            self.heading_error[-1],
            max(self.heading_error),
        )


@dataclass(frozen=True)
class OdometryDrift:
    """How far the odometry's poses, aligned on the truth at the first reading, drifted from the
    true ones over ``readings`` readings: position in metres, heading in radians."""

    readings: int
    final_position_m: float
    max_position_m: float
    mean_position_m: float
    final_heading_rad: float
    max_heading_rad: float
