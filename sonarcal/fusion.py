"""Fusing sensor grids into occupancy maps, in log-odds with prior 0.5 (independent opinions).

Pure numpy, no I/O. Each reading's sensor grid ``P(c | s)`` adds ``logit(p)`` to the cells it
covers (a 0.5 cell adds nothing). Probabilities are clipped to ``[READING_CLIP, 1 − READING_CLIP]``
before the logit, so one reading moves a cell by at most ±2.94, and the sum is clamped to
``±LOGODDS_LIMIT`` (p in [0.01, 0.99]) so that a map can still change its mind.

- :class:`LocalMap`: robot-centred, ``base_link`` frame (the paper's representation). Between
  readings it is resampled with the odometry (bilinear in log-odds): cells that leave the window
  are forgotten, cells that enter are unknown.
- :class:`OdomMap`: ``odom`` frame, grows in blocks of :data:`GROW_BLOCK` cells to cover where the
  sensor looked, up to ``max_cells`` per side (then cells beyond are not mapped, and counted).

A sensor grid cell covers a map cell when the map cell's centre lies in it (nearest lookup).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from . import se2
from .grid import Grid

FloatArray = NDArray[np.float64]
READING_CLIP = 0.05
LOGODDS_LIMIT = float(np.log(0.99 / 0.01))
GROW_BLOCK = 64


def logodds(probability: FloatArray) -> FloatArray:
    """``log(p / (1 − p))`` of probabilities clipped to [READING_CLIP, 1 − READING_CLIP]."""
    p = np.clip(np.asarray(probability, dtype=np.float64), READING_CLIP, 1.0 - READING_CLIP)
    return np.log(p / (1.0 - p))


def probability(lo: FloatArray) -> FloatArray:
    """Inverse of :func:`logodds` (without the clip)."""
    return 1.0 / (1.0 + np.exp(-np.asarray(lo, dtype=np.float64)))


def occupancy_values(lo: FloatArray, known: NDArray[np.bool_]) -> NDArray[np.int8]:
    """``nav_msgs/OccupancyGrid`` data: probability in percent 0–100, -1 where unknown."""
    percent = np.rint(probability(lo) * 100.0).astype(np.int8)
    return np.where(known, percent, np.int8(-1)).astype(np.int8)


def _sensor_lookup(
    points: FloatArray, sensor_pose: FloatArray, sensor_grid: Grid
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Flat sensor-grid cell of each point (..., 2) given in the sensor pose's parent frame."""
    local = se2.transform_points(se2.invert(sensor_pose), points)
    row, col, inside = sensor_grid.cell_index(local)
    return np.where(inside, row * sensor_grid.cells + col, 0), inside


@dataclass
class LocalMap:
    """A robot-centred map: ``logodds`` and ``known`` (cells, cells), indexed [row=y, col=x]."""

    grid: Grid
    logodds: FloatArray = field(init=False)
    known: FloatArray = field(init=False)  # observed fraction of each cell, in [0, 1]
    _lookups: dict[tuple[float, ...], tuple[NDArray[np.int64], NDArray[np.int64]]] = field(
        init=False, default_factory=dict
    )

    def __post_init__(self) -> None:
        self.logodds = np.zeros((self.grid.cells, self.grid.cells))
        self.known = np.zeros((self.grid.cells, self.grid.cells))

    @property
    def known_mask(self) -> NDArray[np.bool_]:
        """Cells that have been observed (more than half of their area, after resampling)."""
        return self.known > 0.5

    def move(self, delta: FloatArray) -> None:
        """Follow the robot: ``delta`` (3,) is its new pose in its previous body frame.

        Every new cell centre is mapped into the previous frame and the previous map sampled
        there bilinearly (outside the previous window: unknown, log-odds 0).
        """
        centres = self.grid.cell_centres()
        previous = se2.transform_points(np.asarray(delta, dtype=np.float64), centres)
        stacked = _bilinear(np.stack([self.logodds, self.known]), previous, self.grid)
        self.logodds, self.known = stacked[0], stacked[1]

    def fuse(self, sensor_logodds: FloatArray, sensor_grid: Grid, mount: FloatArray) -> None:
        """Add one reading's log-odds (c, c) from a sensor at ``mount`` (3,) in the body frame."""
        key = (
            *np.asarray(mount, dtype=np.float64).tolist(),
            sensor_grid.cells,
            sensor_grid.resolution,
        )
        if key not in self._lookups:  # the mount is static: the cell mapping is computed once
            flat, inside = _sensor_lookup(self.grid.cell_centres(), np.asarray(mount), sensor_grid)
            targets = np.flatnonzero(inside.ravel())
            self._lookups[key] = (targets, flat.ravel()[targets])
        targets, sources = self._lookups[key]
        lo = self.logodds.reshape(-1)
        lo[targets] = np.clip(
            lo[targets] + sensor_logodds.reshape(-1)[sources], -LOGODDS_LIMIT, LOGODDS_LIMIT
        )
        self.known.reshape(-1)[targets] = 1.0

    def probabilities(self) -> FloatArray:
        """P(occupied) of every cell; 0.5 where nothing is known."""
        return probability(self.logodds)


def _bilinear(layers: FloatArray, points: FloatArray, grid: Grid) -> FloatArray:
    """Sample layers (L, cells, cells) at points (..., 2) metres; zero outside the grid."""
    cells = grid.cells
    u = (points - grid.origin) / grid.resolution - 0.5  # continuous column, row of each point
    u = np.where(np.abs(u - np.rint(u)) < 1e-9, np.rint(u), u)  # whole-cell moves stay exact
    base = np.floor(u).astype(np.int64)
    frac = u - base
    padded = np.pad(layers, ((0, 0), (1, 1), (1, 1)))
    out = np.zeros((layers.shape[0], *points.shape[:-1]))
    for dc, dr in ((0, 0), (1, 0), (0, 1), (1, 1)):
        col = np.clip(base[..., 0] + dc + 1, 0, cells + 1)
        row = np.clip(base[..., 1] + dr + 1, 0, cells + 1)
        weight = (frac[..., 0] if dc else 1 - frac[..., 0]) * (
            frac[..., 1] if dr else 1 - frac[..., 1]
        )
        out += weight * padded[:, row, col]
    return out


@dataclass
class OdomMap:
    """A map in the ``odom`` frame that grows to cover what the sensor saw.

    ``origin`` is the lower-left corner of cell (0, 0) in odom, metres; the arrays grow in blocks
    of :data:`GROW_BLOCK` cells and at most to ``max_cells`` per side.
    """

    resolution: float
    max_cells: int = 4096
    origin: FloatArray = field(default_factory=lambda: np.zeros(2))
    logodds: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    known: NDArray[np.bool_] = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    cells_not_mapped: int = 0

    def _cover(self, lo: FloatArray, hi: FloatArray) -> None:
        """Grow so that the box [lo, hi] (metres, odom) is inside, within ``max_cells``."""
        res = self.resolution
        if self.logodds.size == 0:
            self.origin = np.floor(lo / res / GROW_BLOCK) * GROW_BLOCK * res
            self.logodds = np.zeros((GROW_BLOCK, GROW_BLOCK))
            self.known = np.zeros((GROW_BLOCK, GROW_BLOCK), dtype=bool)
        height, width = self.logodds.shape
        extent = np.array([width, height]) * res
        need_lo = np.maximum(np.ceil((self.origin - lo) / res / GROW_BLOCK), 0).astype(int)
        need_hi = np.maximum(np.ceil((hi - self.origin - extent) / res / GROW_BLOCK), 0).astype(int)
        grow_lo, grow_hi = need_lo * GROW_BLOCK, need_hi * GROW_BLOCK
        size = np.array([width, height]) + grow_lo + grow_hi
        spare = np.maximum(self.max_cells - np.array([width, height]), 0)
        if (size > self.max_cells).any():  # keep growth within the bound, towards where it's needed
            grow_lo = np.minimum(grow_lo, spare)
            grow_hi = np.minimum(grow_hi, spare - grow_lo)
        if not (grow_lo.any() or grow_hi.any()):
            return
        pad = ((grow_lo[1], grow_hi[1]), (grow_lo[0], grow_hi[0]))
        self.logodds = np.pad(self.logodds, pad)
        self.known = np.pad(self.known, pad)
        self.origin = self.origin - grow_lo * res

    def fuse(self, sensor_logodds: FloatArray, sensor_grid: Grid, sensor_pose: FloatArray) -> None:
        """Add one reading's log-odds (c, c) from a sensor at ``sensor_pose`` (3,) in odom."""
        corners = (
            np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
            * sensor_grid.half_extent
        )
        footprint = se2.transform_points(sensor_pose, corners)
        lo, hi = footprint.min(axis=0), footprint.max(axis=0)
        self._cover(lo, hi)
        res = self.resolution
        first = np.floor((lo - self.origin) / res).astype(int)
        last = np.floor((hi - self.origin) / res).astype(int)
        height, width = self.logodds.shape
        cols = np.arange(max(first[0], 0), min(last[0], width - 1) + 1)
        rows = np.arange(max(first[1], 0), min(last[1], height - 1) + 1)
        self.cells_not_mapped += int((last - first + 1).prod() - cols.size * rows.size)
        if cols.size == 0 or rows.size == 0:
            return
        cc, rr = np.meshgrid(cols, rows)
        centres = self.origin + (np.stack([cc, rr], axis=-1) + 0.5) * res
        flat, inside = _sensor_lookup(centres, sensor_pose, sensor_grid)
        r, c = rr[inside], cc[inside]
        self.logodds[r, c] = np.clip(
            self.logodds[r, c] + sensor_logodds.reshape(-1)[flat[inside]],
            -LOGODDS_LIMIT,
            LOGODDS_LIMIT,
        )
        self.known[r, c] = True

    def probabilities(self) -> FloatArray:
        """P(occupied) of every cell; 0.5 where nothing is known."""
        return probability(self.logodds)
