"""How well a fused odom map matches a simulated world's ground truth (``/ground_truth/map``).

Pure numpy. The truth is a ``nav_msgs/OccupancyGrid`` in ``map`` (100 occupied, 0 free, -1
outside the room), usually finer than the fused map. Each fused cell is labelled from the truth
cells under it, sampled at ``k × k`` points (``k = ceil(fused resolution / truth resolution)``):
**obstacle** if any point is occupied, **free** if every point is free, else not compared. Only
the cells the fused map knows (some reading covered them) are scored:

- Brier ``mean((p − y)²)`` over those cells, y = 1 obstacle, 0 free;
- ``obstacles_occupied``: the fraction of known obstacle cells with p > 0.5;
- ``free_free``: the fraction of known free cells with p < 0.5.

The fused map lives in ``odom``; ``map_from_odom`` (the odom frame's pose in ``map``) places it on
the truth. ``convert`` takes it from the first reading's true and odometry poses, so odometry
drift after that reading misplaces what is fused later (docs/convert.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import se2

FloatArray = NDArray[np.float64]
_CHUNK = 65536  # fused cells labelled at a time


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


def truth_labels(
    truth: TruthMap,
    map_from_odom: FloatArray,
    cells: NDArray[np.int64],
    origin: FloatArray,
    resolution: float,
) -> NDArray[np.int8]:
    """Labels (n,) int8 of fused cells: 1 obstacle, 0 free, -1 not comparable.

    Args:
        truth: the ground truth.
        map_from_odom: (3,) the odom frame's pose in ``map``.
        cells: (n, 2) row, col of fused cells.
        origin: (2,) the fused map's corner in odom, metres; resolution: its cell size.
    """
    k = max(1, math.ceil(resolution / truth.resolution - 1e-9))
    offsets = (np.arange(k) + 0.5) / k * resolution
    sub = np.stack(np.meshgrid(offsets, offsets), axis=-1).reshape(-1, 2)  # (k², 2) x, y
    to_truth = se2.compose(se2.invert(truth.origin), map_from_odom)
    height, width = truth.data.shape
    out = np.empty(cells.shape[0], dtype=np.int8)
    for start in range(0, cells.shape[0], _CHUNK):
        part = cells[start : start + _CHUNK]
        corners = origin + part[:, ::-1] * resolution  # (m, 2) x, y of each cell's corner
        points = se2.transform_points(to_truth, corners[:, None, :] + sub[None, :, :])
        col = np.floor(points[..., 0] / truth.resolution).astype(np.int64)
        row = np.floor(points[..., 1] / truth.resolution).astype(np.int64)
        inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        values = np.where(
            inside, truth.data[np.clip(row, 0, height - 1), np.clip(col, 0, width - 1)], -1
        )
        occupied = (values >= 50).any(axis=1)
        free = ((values >= 0) & (values < 50)).all(axis=1)
        out[start : start + _CHUNK] = np.where(occupied, 1, np.where(free, 0, -1))
    return out


def map_scores(
    probabilities: FloatArray,
    known: NDArray[np.bool_],
    origin: FloatArray,
    resolution: float,
    *,
    truth: TruthMap,
    map_from_odom: FloatArray,
) -> dict[str, float | int]:
    """Brier, ``obstacles_occupied`` and ``free_free`` of a fused map (h, w) on the truth."""
    cells = np.argwhere(known)
    labels = truth_labels(truth, map_from_odom, cells, origin, resolution)
    compared = labels >= 0
    p = probabilities[cells[compared, 0], cells[compared, 1]]
    y = labels[compared].astype(np.float64)
    obstacle, free = y == 1, y == 0
    nan = float("nan")
    return {
        "cells_known": int(cells.shape[0]),
        "cells_compared": int(p.shape[0]),
        "obstacle_cells": int(np.count_nonzero(obstacle)),
        "free_cells": int(np.count_nonzero(free)),
        "brier": float(np.mean((p - y) ** 2)) if p.size else nan,
        "obstacles_occupied": float(np.mean(p[obstacle] > 0.5)) if obstacle.any() else nan,
        "free_free": float(np.mean(p[free] < 0.5)) if free.any() else nan,
    }
