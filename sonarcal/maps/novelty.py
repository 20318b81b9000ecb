"""How much of a reading is new: readings of one wall from one place are not independent evidence.

Independent-opinion fusion adds every reading's evidence in full. A robot that reads at 10 Hz while
it moves at 0.4 m/s takes a dozen readings of a wall from within one cell, and adding them all
counts one observation a dozen times (docs/maps.md measures the cost). :class:`ReadingNovelty`
weighs reading ``i`` by ``1 / k_i``, where ``k_i`` counts it and the readings among the
``window`` before it that the sensor took from within ``distance`` of its position and ``angle``
of its heading: a stationary sensor's ``n`` readings weigh ``1 + ½ + … + 1/n ≈ ln n + 0.58``, a
sensor that moves a cell between readings weighs each fully. Streaming: it keeps the last
``window`` sensor poses across calls.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid
from ..models.support import FusionPolicy

FloatArray = NDArray[np.float64]


class ReadingNovelty:
    """Weights ``1 / k`` of readings in time order (module docstring).

    Args:
        distance: m, how close a sensor position counts as the same place (a cell).
        angle: rad, how close a heading counts as the same view (half the cone).
        window: how many earlier readings are compared (≥ 1).
    """

    def __init__(self, distance: float, angle: float, window: int) -> None:
        if not (distance > 0 and angle > 0 and window >= 1):
            raise ValueError(
                f"novelty needs distance, angle > 0 and window >= 1, got {distance}, {angle}, "
                f"{window}"
            )
        self.distance, self.angle, self.window = distance, angle, window
        self._recent = np.zeros((0, 3))

    @classmethod
    def of_policy(
        cls, policy: FusionPolicy | None, grid: Grid, cone_width: float
    ) -> ReadingNovelty | None:
        """The novelty weights ``policy`` asks for (None: no policy, or a window of 0): same place
        = within one cell of the sensor grid, same view = within half the cone (rad)."""
        if policy is None or policy.novelty_window == 0:
            return None
        return cls(grid.resolution, cone_width / 2.0, policy.novelty_window)

    def weights(self, sensor_poses: FloatArray) -> FloatArray:
        """(k,) weights in (0, 1] of the next k readings at sensor poses (k, 3) (x, y, yaw)."""
        poses = np.concatenate([self._recent, np.asarray(sensor_poses, dtype=np.float64)])
        start = self._recent.shape[0]
        count = np.ones(poses.shape[0] - start)
        for lag in range(1, min(self.window, poses.shape[0] - 1) + 1):
            now, before = poses[max(start, lag) :], poses[max(start, lag) - lag : -lag]
            near = np.hypot(now[:, 0] - before[:, 0], now[:, 1] - before[:, 1]) < self.distance
            turn = np.abs((now[:, 2] - before[:, 2] + math.pi) % (2.0 * math.pi) - math.pi)
            count[max(start, lag) - start :] += near & (turn < self.angle)
        self._recent = poses[-self.window :]
        return 1.0 / count
