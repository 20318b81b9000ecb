"""A simulated world's ground truth (``/ground_truth/map``) as ``convert`` keeps it.

Pure numpy. The truth is a ``nav_msgs/OccupancyGrid`` in ``map`` (100 occupied, 0 free, -1
outside the room), usually finer than the fused map. :mod:`sonarcal.maps.mapscore` scores a fused
map on it (the one map score of the report, the demo and the benchmark).

The fused map lives in ``odom``; ``map_from_odom`` (the odom frame's pose in ``map``) places it on
the truth. ``convert`` takes it from the first reading's true and odometry poses, so odometry
drift after that reading misplaces what is fused later (docs/convert.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import se2

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TruthMap:
    """A ground-truth grid: ``data`` (h, w) int8, ``origin`` (3,) the pose of cell (0, 0)'s
    corner in ``map``, ``resolution`` metres."""

    data: NDArray[np.int8]
    origin: FloatArray
    resolution: float

    @classmethod
    def from_message(cls, message: Any) -> TruthMap:
        """From a decoded ``nav_msgs/msg/OccupancyGrid``."""
        info = message.info
        q = info.origin.orientation
        yaw = float(se2.yaw_from_quaternion(q.x, q.y, q.z, q.w))
        data = np.asarray(message.data, dtype=np.int8).reshape(int(info.height), int(info.width))
        origin = np.array([info.origin.position.x, info.origin.position.y, yaw])
        return cls(data, origin, float(info.resolution))

    def same_as(self, other: TruthMap) -> bool:
        return (
            self.resolution == other.resolution
            and np.array_equal(self.origin, other.origin)
            and np.array_equal(self.data, other.data)
        )
