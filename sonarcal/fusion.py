"""Fusing sensor grids into occupancy maps, in log-odds with prior 0.5 (independent opinions).

Pure numpy, no I/O. Each reading adds its evidence (log-odds, e.g. ``logit(p)`` of its sensor
grid ``P(c | s)``; a 0.5 cell adds nothing) to the map cells it covers. Probabilities are clipped to
``[READING_CLIP, 1 − READING_CLIP]`` before the logit, so one reading moves a cell by at most
±2.94, and the sum is clamped to ``±LOGODDS_LIMIT`` (p in [0.01, 0.99]) so that a map can still
change its mind.

- :class:`LocalMap`: robot-centred, ``base_link`` frame (the paper's representation). Between
  readings it is resampled with the odometry (bilinear in log-odds): cells that leave the window
  are forgotten, cells that enter are unknown.
- :class:`OdomMap`: ``odom`` frame, grows in blocks of :data:`GROW_BLOCK` cells to cover where the
  sensor looked, up to ``max_cells`` per side (then cells beyond are not mapped, and counted).

A sensor grid cell covers a map cell when the map cell's centre lies in it (nearest lookup).
docs/convert.md has the equations, the resampling error and the memory bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from . import se2
from .grid import Grid

FloatArray = NDArray[np.float64]
READING_CLIP = 0.05
LOGODDS_LIMIT = float(np.log(0.99 / 0.01))
GROW_BLOCK = 64
_PAD = 2  # zero border of the local map's layers: a clipped corner index always lands in it
_SNAP = 1e-9  # resampling coordinates this close to whole cells are taken as whole cells


def logodds(probability: FloatArray) -> FloatArray:
    """``log(p / (1 − p))`` of probabilities clipped to [READING_CLIP, 1 − READING_CLIP]."""
    p = np.clip(np.asarray(probability, dtype=np.float64), READING_CLIP, 1.0 - READING_CLIP)
    return np.log(p / (1.0 - p))


def probability(lo: FloatArray) -> FloatArray:
    """Inverse of :func:`logodds` (without the clip)."""
    return 1.0 / (1.0 + np.exp(-np.asarray(lo, dtype=np.float64)))


_PERCENT_STEPS = 1 << 14
_PERCENT_LOOKUP = np.rint(
    probability(np.linspace(-LOGODDS_LIMIT, LOGODDS_LIMIT, _PERCENT_STEPS + 1)) * 100.0
).astype(np.int8)


def occupancy_values(lo: FloatArray, known: NDArray[np.bool_]) -> NDArray[np.int8]:
    """``nav_msgs/OccupancyGrid`` data: probability in percent 0–100, -1 where unknown.

    Log-odds within ``±LOGODDS_LIMIT`` (every map's range) go through a table of 2¹⁴ + 1 steps
    (a step is 5.6e-4 in log-odds, at most 0.014 percentage points); values beyond are exact.
    """
    lo = np.asarray(lo, dtype=np.float64)
    scaled = (lo + LOGODDS_LIMIT) * (_PERCENT_STEPS / (2.0 * LOGODDS_LIMIT))
    index = np.rint(scaled, out=scaled)
    inside = (index >= 0) & (index <= _PERCENT_STEPS)
    percent = _PERCENT_LOOKUP.take(np.where(inside, index, 0).astype(np.intp))
    if not inside.all():
        exact = np.rint(probability(lo) * 100.0).astype(np.int8)
        percent = np.where(inside, percent, exact)
    return np.where(known, percent, np.int8(-1)).astype(np.int8)


def _sensor_lookup(
    points: FloatArray, sensor_pose: FloatArray, sensor_grid: Grid
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Flat sensor-grid cell of each point (..., 2) given in the sensor pose's parent frame."""
    local = se2.transform_points(se2.invert(sensor_pose), points)
    row, col, inside = sensor_grid.cell_index(local)
    return np.where(inside, row * sensor_grid.cells + col, 0), inside


def _snap(value: float, tolerance: float) -> float:
    nearest = round(value)
    return float(nearest) if abs(value - nearest) < tolerance else value


class LocalMap:
    """A robot-centred map, arrays (cells, cells) indexed [row=y, col=x] in the body frame.

    Attributes:
        logodds: summed evidence of every cell (0 = unknown, p = 0.5).
        known: observed fraction of each cell in [0, 1] (1 after a reading covered it; resampling
            blends it like the log-odds).
        observations: with ``count_observations``, how many readings covered each cell
            (resampled likewise); otherwise None.
    """

    def __init__(self, grid: Grid, *, count_observations: bool = False) -> None:
        self.grid = grid
        n = grid.cells
        layers = 3 if count_observations else 2
        self._layers = np.zeros((layers, n + 2 * _PAD, n + 2 * _PAD))
        index = np.arange(n, dtype=np.float64)
        self._cols = np.tile(index, n)  # (n²,) column of each cell, row-major
        self._rows = np.repeat(index, n)
        self._lookups: dict[tuple[float, ...], tuple[NDArray[np.intp], NDArray[np.intp]]] = {}

    def _layer(self, k: int) -> FloatArray:
        return self._layers[k, _PAD:-_PAD, _PAD:-_PAD]

    @property
    def logodds(self) -> FloatArray:
        return self._layer(0)

    @logodds.setter
    def logodds(self, value: FloatArray) -> None:
        self._layer(0)[...] = value

    @property
    def known(self) -> FloatArray:
        return self._layer(1)

    @known.setter
    def known(self, value: FloatArray) -> None:
        self._layer(1)[...] = value

    @property
    def observations(self) -> FloatArray | None:
        return self._layer(2) if self._layers.shape[0] > 2 else None

    @property
    def known_mask(self) -> NDArray[np.bool_]:
        """Cells that have been observed (more than half of their area, after resampling)."""
        return self.known > 0.5

    def move(self, delta: FloatArray) -> None:
        """Follow the robot: ``delta`` (3,) is its new pose in its previous body frame.

        Every new cell centre is mapped into the previous frame and the previous map sampled
        there bilinearly (outside the previous window: unknown, log-odds 0). Whole-cell
        translations and quarter turns are exact.
        """
        x, y, yaw = (float(v) for v in np.asarray(delta, dtype=np.float64))
        if x == 0.0 and y == 0.0 and yaw == 0.0:
            return
        c, s = _snap(math.cos(yaw), 1e-12), _snap(math.sin(yaw), 1e-12)
        n = self.grid.cells
        res = self.grid.resolution
        h = (n - 1) / 2.0  # the centre, in cell indices
        # u_old = R · (idx_new − h) + h + t / res, idx = (col, row)
        bx = _snap(h - c * h + s * h + x / res, _SNAP)
        by = _snap(h - s * h - c * h + y / res, _SNAP)
        u_col = c * self._cols
        u_col -= s * self._rows
        u_col += bx
        u_row = s * self._cols
        u_row += c * self._rows
        u_row += by
        self._layers[:, _PAD:-_PAD, _PAD:-_PAD] = self._bilinear(u_col, u_row).reshape(-1, n, n)

    def _bilinear(self, u_col: FloatArray, u_row: FloatArray) -> FloatArray:
        """Every layer sampled at continuous cell indices (k,): (layers, k); zero outside."""
        n = self.grid.cells
        stride = n + 2 * _PAD
        col0 = np.floor(u_col)
        row0 = np.floor(u_row)
        f_col = u_col - col0
        f_row = u_row - row0
        np.clip(col0, -_PAD, n, out=col0)
        np.clip(row0, -_PAD, n, out=row0)
        row0 += _PAD
        row0 *= stride
        row0 += col0
        base = row0.astype(np.intp)
        base += _PAD
        flat = self._layers.reshape(self._layers.shape[0], -1)
        a = flat.take(base, axis=1)
        b = flat.take(base + 1, axis=1)
        b -= a
        b *= f_col
        a += b  # the top edge
        base += stride
        d = flat.take(base, axis=1)
        e = flat.take(base + 1, axis=1)
        e -= d
        e *= f_col
        d += e  # the bottom edge
        d -= a
        d *= f_row
        a += d
        return a

    def sample(self, points: FloatArray) -> FloatArray:
        """Every layer (log-odds, known[, observations]) sampled bilinearly at points (..., 2) m.

        Returns:
            (layers, ...) float64; zero outside the map.
        """
        points = np.asarray(points, dtype=np.float64)
        u = (points.reshape(-1, 2) - self.grid.origin) / self.grid.resolution - 0.5
        u = np.where(np.abs(u - np.rint(u)) < _SNAP, np.rint(u), u)
        out = self._bilinear(np.ascontiguousarray(u[:, 0]), np.ascontiguousarray(u[:, 1]))
        return out.reshape(-1, *points.shape[:-1])

    def fuse(self, sensor_logodds: FloatArray, sensor_grid: Grid, mount: FloatArray) -> None:
        """Add one reading's evidence (c, c) from a sensor at ``mount`` (3,) in the body frame."""
        key = (
            *np.asarray(mount, dtype=np.float64).tolist(),
            sensor_grid.cells,
            sensor_grid.resolution,
        )
        if key not in self._lookups:  # the mount is static: the cell mapping is computed once
            flat, inside = _sensor_lookup(self.grid.cell_centres(), np.asarray(mount), sensor_grid)
            n = self.grid.cells
            stride = n + 2 * _PAD
            rows, cols = np.nonzero(inside)
            targets = ((rows + _PAD) * stride + cols + _PAD).astype(np.intp)
            self._lookups[key] = (targets, flat[rows, cols].astype(np.intp))
        targets, sources = self._lookups[key]
        plane = self._layers[0].reshape(-1)
        values = plane.take(targets) + sensor_logodds.reshape(-1).take(sources)
        plane[targets] = np.clip(values, -LOGODDS_LIMIT, LOGODDS_LIMIT, out=values)
        self._layers[1].reshape(-1)[targets] = 1.0
        if self._layers.shape[0] > 2:
            self._layers[2].reshape(-1)[targets] += 1.0

    def probabilities(self) -> FloatArray:
        """P(occupied) of every cell; 0.5 where nothing is known."""
        return probability(self.logodds)


@dataclass
class OdomMap:
    """A map in the ``odom`` frame that grows to cover what the sensor saw.

    ``origin`` is the lower-left corner of cell (0, 0) in odom, metres; the arrays grow in blocks
    of :data:`GROW_BLOCK` cells and at most to ``max_cells`` per side (9 bytes a cell: at most
    151 MB at the default 4096).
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
        if (lo >= self.origin).all() and (hi <= self.origin + extent).all():
            return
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
        """Add one reading's evidence (c, c) from a sensor at ``sensor_pose`` (3,) in odom."""
        px, py, yaw = (float(v) for v in sensor_pose)
        c, s = math.cos(yaw), math.sin(yaw)
        half = sensor_grid.half_extent
        reach = half * (abs(c) + abs(s))  # half the side of the footprint's bounding box
        lo = np.array([px - reach, py - reach])
        hi = np.array([px + reach, py + reach])
        self._cover(lo, hi)
        res = self.resolution
        first = np.floor((lo - self.origin) / res).astype(int)
        last = np.floor((hi - self.origin) / res).astype(int)
        height, width = self.logodds.shape
        c0, c1 = max(first[0], 0), min(last[0], width - 1) + 1
        r0, r1 = max(first[1], 0), min(last[1], height - 1) + 1
        self.cells_not_mapped += int((last - first + 1).prod() - max(c1 - c0, 0) * max(r1 - r0, 0))
        if c1 <= c0 or r1 <= r0:
            return
        scale = 1.0 / sensor_grid.resolution
        cells = sensor_grid.cells
        dx = (self.origin[0] + (np.arange(c0, c1) + 0.5) * res - px) * scale
        dy = (self.origin[1] + (np.arange(r0, r1) + 0.5) * res - py) * scale
        offset = half * scale
        # each map cell centre's sensor-grid cell: x = c·dx + s·dy, y = c·dy − s·dx (cells)
        col = np.floor((c * dx + offset)[None, :] + (s * dy)[:, None]).astype(np.intp)
        row = np.floor((c * dy + offset)[:, None] - (s * dx)[None, :]).astype(np.intp)
        inside = (col.view(np.uintp) < cells) & (row.view(np.uintp) < cells)
        row *= cells
        row += col
        source = np.where(inside, row, cells * cells)  # the sentinel: evidence 0
        evidence = np.append(sensor_logodds.reshape(-1), 0.0)
        window = self.logodds[r0:r1, c0:c1]
        window += evidence.take(source)
        np.clip(window, -LOGODDS_LIMIT, LOGODDS_LIMIT, out=window)
        self.known[r0:r1, c0:c1] |= inside

    def probabilities(self) -> FloatArray:
        """P(occupied) of every cell; 0.5 where nothing is known."""
        return probability(self.logodds)
