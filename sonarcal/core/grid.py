"""The sensor-centred square grid of SPEC §2 and the geometry of its cells.

``cells × cells`` cells of ``resolution`` metres, centred on the sensor, x along the boresight.
Arrays are indexed ``[row, col] = [y, x]``; cell (0, 0) has its lower-left corner at
``(-cells/2·res, -cells/2·res)`` (the ``nav_msgs/OccupancyGrid`` convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Grid:
    """``cells × cells`` square cells of ``resolution`` metres, centred on the origin."""

    cells: int = 16
    resolution: float = 0.25

    def __post_init__(self) -> None:
        if not (isinstance(self.cells, int) and 2 <= self.cells <= 1024):
            raise InputError(f"grid cells must be an integer in [2, 1024], got {self.cells!r}")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise InputError(f"grid resolution must be a positive number, got {self.resolution!r}")

    @property
    def half_extent(self) -> float:
        """Distance from the centre to an edge, metres."""
        return self.cells * self.resolution / 2.0

    @property
    def origin(self) -> float:
        """x (and y) of the lower-left corner of cell (0, 0), metres."""
        return -self.half_extent

    def cell_index(self, points: FloatArray) -> tuple[IntArray, IntArray, NDArray[np.bool_]]:
        """Cells of points in the grid frame.

        Args:
            points: (..., 2) x, y in metres in the grid's frame.

        Returns:
            ``(row, col, inside)``: each of shape (...); row/col are only meaningful where inside.
        """
        idx = np.floor((np.asarray(points, dtype=np.float64) - self.origin) / self.resolution)
        col = idx[..., 0]
        row = idx[..., 1]
        inside = (col >= 0) & (col < self.cells) & (row >= 0) & (row < self.cells)
        return row.astype(np.int64), col.astype(np.int64), inside

    def cell_centres(self) -> FloatArray:
        """(cells, cells, 2) x, y of every cell centre in metres, indexed ``[row, col]``."""
        axis = self.origin + (np.arange(self.cells) + 0.5) * self.resolution
        xs, ys = np.meshgrid(axis, axis)  # xs varies along columns, ys along rows
        return np.stack([xs, ys], axis=-1)

    def to_json(self) -> dict[str, float | int]:
        """The grid as stored in every file's ``meta``."""
        return {"cells": self.cells, "resolution": self.resolution}

    @classmethod
    def from_json(cls, data: object) -> Grid:
        """Inverse of :meth:`to_json`; a malformed value is an :class:`InputError`."""
        if not isinstance(data, dict) or "cells" not in data or "resolution" not in data:
            raise InputError(f"grid description must have 'cells' and 'resolution', got {data!r}")
        return cls(cells=int(data["cells"]), resolution=float(data["resolution"]))
