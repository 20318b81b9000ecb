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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import se2
from .grid import Grid

FloatArray = NDArray[np.float64]
READING_CLIP = 0.05
LOGODDS_LIMIT = float(np.log(0.99 / 0.01))
GROW_BLOCK = 64
_MANY = 64  # readings fused into the odom map at a time by fuse_many
_SNAP = 1e-9  # resampling coordinates this close to whole cells are taken as whole cells


def logodds(probability: FloatArray) -> FloatArray:
    """``log(p / (1 − p))`` of probabilities clipped to [READING_CLIP, 1 − READING_CLIP]."""
    p = np.clip(np.asarray(probability, dtype=np.float64), READING_CLIP, 1.0 - READING_CLIP)
    return np.log(p / (1.0 - p))


def probability(lo: NDArray[np.floating]) -> FloatArray:
    """Inverse of :func:`logodds` (without the clip), float64."""
    return 1.0 / (1.0 + np.exp(-np.asarray(lo, dtype=np.float64)))


_PERCENT_STEPS = 1 << 14
_PERCENT_LOOKUP = np.append(  # percent at 2¹⁴ + 1 steps over ±LOGODDS_LIMIT, then -1 (unknown)
    np.rint(probability(np.linspace(-LOGODDS_LIMIT, LOGODDS_LIMIT, _PERCENT_STEPS + 1)) * 100.0),
    -1.0,
).astype(np.int8)


def occupancy_values(lo: NDArray[np.floating], known: NDArray[np.bool_]) -> NDArray[np.int8]:
    """``nav_msgs/OccupancyGrid`` data: probability in percent 0–100, -1 where unknown.

    Log-odds within ``±LOGODDS_LIMIT`` (every map's range) go through a table of 2¹⁴ + 1 steps
    (a step is 5.6e-4 in log-odds, at most 0.014 percentage points); values beyond are exact.
    """
    lo = np.asarray(lo)
    bound = LOGODDS_LIMIT * (1.0 + 1e-6)  # float32 rounds the clamp bound up by < 1e-7
    if lo.size and not (lo.min() >= -bound and lo.max() <= bound):
        exact = np.rint(probability(lo.astype(np.float64)) * 100.0).astype(np.int8)
        return np.where(known, exact, np.int8(-1)).astype(np.int8)
    step = _PERCENT_STEPS / (2.0 * LOGODDS_LIMIT)
    scaled = lo * lo.dtype.type(step)
    scaled += lo.dtype.type(LOGODDS_LIMIT * step + 0.5)  # + 0.5: truncation rounds
    index = scaled.astype(np.int32)
    np.minimum(index, _PERCENT_STEPS, out=index)
    index[~known] = _PERCENT_STEPS + 1
    return _PERCENT_LOOKUP.take(index)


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

    Attributes (float32 views of the map's state):
        logodds: summed evidence of every cell (0 = unknown, p = 0.5).
        known: observed fraction of each cell in [0, 1] (1 after a reading covered it; resampling
            blends it like the log-odds).
        observations: with ``count_observations``, how many readings covered each cell
            (resampled likewise); otherwise None.

    The state is float32 and holds log-odds and known fraction as the real and imaginary parts
    of one complex64 array, so that resampling gathers both with one ``take`` per corner (float32
    rounds a log-odds of at most ±4.6 by < 3e-7).
    """

    def __init__(self, grid: Grid, *, count_observations: bool = False) -> None:
        self.grid = grid
        n = grid.cells
        self._pad = pad = n  # zero border: a moved cell's corners land in it without clipping
        side = n + 2 * pad
        self._inner = (slice(pad, pad + n), slice(pad, pad + n))
        self._state = np.zeros((side, side), dtype=np.complex64)
        self._flat = self._state.reshape(-1)  # a view: the state is only ever written in place
        self._count = np.zeros((side, side), dtype=np.float32) if count_observations else None
        index = np.arange(n, dtype=np.float32)
        # (3, n²) column, row and 1 of every cell, row-major: the move's affine map is one matmul
        self._cells = np.stack([np.tile(index, n), np.repeat(index, n), np.ones(n * n, np.float32)])
        self._lookups: dict[tuple[float, ...], tuple[NDArray[np.intp], NDArray[np.intp]]] = {}

    @property
    def logodds(self) -> NDArray[np.float32]:
        return self._state.real[self._inner]

    @logodds.setter
    def logodds(self, value: FloatArray) -> None:
        self._state.real[self._inner] = value

    @property
    def known(self) -> NDArray[np.float32]:
        return self._state.imag[self._inner]

    @known.setter
    def known(self, value: FloatArray) -> None:
        self._state.imag[self._inner] = value

    @property
    def observations(self) -> NDArray[np.float32] | None:
        return None if self._count is None else self._count[self._inner]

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
        reach = h * (abs(c) + abs(s)) + math.hypot(x, y) / res  # farthest |u − h| of a new cell
        if reach > h + (n - 1) * math.sqrt(2.0):  # nothing of the old window is in the new one
            self._state[self._inner] = 0.0
            if self._count is not None:
                self._count[self._inner] = 0.0
            return
        affine = np.array([[c, -s, bx], [s, c, by]], dtype=np.float32)
        u = affine @ self._cells  # (2, n²) old column, row of every new cell
        state, count = self._bilinear(u, clip=h + reach >= n + self._pad - 1)
        self._state[self._inner] = state.reshape(n, n)
        if self._count is not None and count is not None:
            self._count[self._inner] = count.reshape(n, n)

    def _bilinear(
        self, u: NDArray[np.floating], *, clip: bool = True
    ) -> tuple[NDArray[np.complex64], NDArray[np.float32] | None]:
        """The state (and counts) sampled at continuous cell indices u (2, k) col, row; zero
        outside. ``clip=False`` when every u lies within the zero border (no index check)."""
        n, pad = self.grid.cells, self._pad
        stride = n + 2 * pad
        low = np.floor(u)
        frac = u - low
        if clip:
            np.clip(low, -pad, n + pad - 2, out=low)
        base = (low[1] * stride + low[0]).astype(np.intp)
        base += pad * (stride + 1)
        f_col, f_row = frac[0], frac[1]
        out = [
            self._blend(layer.reshape(-1), base, stride, f_col, f_row) for layer in self._layers()
        ]
        return out[0], out[1] if len(out) > 1 else None

    def _layers(self) -> list[NDArray[Any]]:
        return [self._state] if self._count is None else [self._state, self._count]

    @staticmethod
    def _blend(
        flat: NDArray[Any],
        base: NDArray[np.intp],
        stride: int,
        f_col: NDArray[np.floating],
        f_row: NDArray[np.floating],
    ) -> NDArray[Any]:
        # the four corners: views of the flat layer shifted by 0, 1, stride, stride + 1
        a, b, d, e = (flat[shift:].take(base) for shift in (0, 1, stride, stride + 1))
        b -= a
        b *= f_col
        a += b  # along the lower edge
        e -= d
        e *= f_col
        d += e  # along the upper edge
        d -= a
        d *= f_row
        a += d
        return a

    def sample(self, points: FloatArray) -> FloatArray:
        """Log-odds, known[, observations] sampled bilinearly at points (..., 2) m (body frame).

        Returns:
            (layers, ...) float64; zero outside the map.
        """
        points = np.asarray(points, dtype=np.float64)
        u = (points.reshape(-1, 2) - self.grid.origin) / self.grid.resolution - 0.5
        u = np.where(np.abs(u - np.rint(u)) < _SNAP, np.rint(u), u)
        state, count = self._bilinear(np.ascontiguousarray(u.T))
        layers = [state.real, state.imag] + ([] if count is None else [count])
        return np.stack(layers).astype(np.float64).reshape(-1, *points.shape[:-1])

    def fuse(self, sensor_logodds: FloatArray, sensor_grid: Grid, mount: FloatArray) -> None:
        """Add one reading's evidence (c, c) from a sensor at ``mount`` (3,) in the body frame."""
        key = (
            *np.asarray(mount, dtype=np.float64).tolist(),
            sensor_grid.cells,
            sensor_grid.resolution,
        )
        if key not in self._lookups:  # the mount is static: the cell mapping is computed once
            flat, inside = _sensor_lookup(self.grid.cell_centres(), np.asarray(mount), sensor_grid)
            n, pad = self.grid.cells, self._pad
            rows, cols = np.nonzero(inside)
            targets = ((rows + pad) * (n + 2 * pad) + cols + pad).astype(np.intp)
            self._lookups[key] = (targets, flat[rows, cols].astype(np.intp))
        targets, sources = self._lookups[key]
        real = self._flat.real
        values = real.take(targets)
        values += sensor_logodds.reshape(-1).take(sources)
        np.minimum(values, LOGODDS_LIMIT, out=values)
        np.maximum(values, -LOGODDS_LIMIT, out=values)
        real[targets] = values
        self._flat.imag[targets] = 1.0  # known
        if self._count is not None:
            self._count.reshape(-1)[targets] += 1.0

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
        res = self.resolution
        height, width = self.logodds.shape
        ox, oy = (float(v) for v in self.origin)
        if not (
            height
            and px - reach >= ox
            and py - reach >= oy
            and px + reach <= ox + width * res
            and py + reach <= oy + height * res
        ):
            self._cover(np.array([px - reach, py - reach]), np.array([px + reach, py + reach]))
            height, width = self.logodds.shape
            ox, oy = (float(v) for v in self.origin)
        first_c, last_c = math.floor((px - reach - ox) / res), math.floor((px + reach - ox) / res)
        first_r, last_r = math.floor((py - reach - oy) / res), math.floor((py + reach - oy) / res)
        c0, c1 = max(first_c, 0), min(last_c, width - 1) + 1
        r0, r1 = max(first_r, 0), min(last_r, height - 1) + 1
        wanted = (last_c - first_c + 1) * (last_r - first_r + 1)
        self.cells_not_mapped += wanted - max(c1 - c0, 0) * max(r1 - r0, 0)
        if c1 <= c0 or r1 <= r0:
            return
        scale = 1.0 / sensor_grid.resolution
        cells = sensor_grid.cells
        index = np.arange(max(c1 - c0, r1 - r0), dtype=np.float64) * (res * scale)
        dx = index[: c1 - c0] + ((ox + (c0 + 0.5) * res - px) * scale)  # map cell centres
        dy = index[: r1 - r0] + ((oy + (r0 + 0.5) * res - py) * scale)  # from the sensor, cells
        # each centre's cell of the sensor grid: x = c·dx + s·dy, y = c·dy − s·dx (+ half)
        along = np.multiply.outer((c, -s), dx)  # (2, w)
        along += half * scale
        across = np.multiply.outer((s, c), dy)  # (2, h)
        cell = np.floor(along[:, None, :] + across[:, :, None]).astype(np.intp)  # (2, h, w)
        inside = (cell.view(np.uintp) < cells).all(axis=0)
        flat = cell[1]
        flat *= cells
        flat += cell[0]
        values = sensor_logodds.reshape(-1).take(flat, mode="clip")
        values *= inside
        window = self.logodds[r0:r1, c0:c1]
        window += values
        np.minimum(window, LOGODDS_LIMIT, out=window)
        np.maximum(window, -LOGODDS_LIMIT, out=window)
        self.known[r0:r1, c0:c1] |= inside

    def fuse_many(
        self,
        sensor_logodds: FloatArray,
        sensor_grid: Grid,
        sensor_poses: FloatArray,
        *,
        snapshots: Sequence[int] = (),
    ) -> list[tuple[FloatArray, NDArray[np.bool_], FloatArray]]:
        """:meth:`fuse` of k readings (k, c, c) at poses (k, 3), in order, vectorised.

        The sums equal k calls of :meth:`fuse` bit for bit: they are accumulated in the same
        order, and the cells whose running sum leaves ``±LOGODDS_LIMIT`` are clamped reading by
        reading. The map grows once per block of :data:`_MANY` readings (to cover the block).

        Returns:
            For each index in ``snapshots`` (ascending): ``(logodds, known, origin)`` of the map
            right after that reading.
        """
        wanted = sorted(snapshots)
        out: list[tuple[FloatArray, NDArray[np.bool_], FloatArray]] = []
        for start in range(0, sensor_poses.shape[0], _MANY):
            stop = start + _MANY
            local = [i - start for i in wanted if start <= i < stop]
            part = slice(start, stop)
            out += self._fuse_block(sensor_logodds[part], sensor_grid, sensor_poses[part], local)
        return out

    def _fuse_block(
        self, lo: FloatArray, sensor_grid: Grid, poses: FloatArray, wanted: list[int]
    ) -> list[tuple[FloatArray, NDArray[np.bool_], FloatArray]]:
        k = poses.shape[0]
        if k == 0:
            return []
        res = self.resolution
        cos, sin = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        half = sensor_grid.half_extent
        reach = half * (np.abs(cos) + np.abs(sin))
        low = poses[:, :2] - reach[:, None]
        high = poses[:, :2] + reach[:, None]
        if self.logodds.size == 0:
            self._cover(low[0], high[0])  # as the first fuse() would: the same block alignment
        self._cover(low.min(axis=0), high.max(axis=0))
        height, width = self.logodds.shape
        first = np.floor((low - self.origin) / res).astype(np.int64)  # (k, 2) col, row
        last = np.floor((high - self.origin) / res).astype(np.int64)
        side = int((last - first).max()) + 1
        steps = np.arange(side)
        cols = first[:, 0:1] + steps  # (k, side) map columns of each reading's box
        rows = first[:, 1:2] + steps
        in_box = steps <= (last - first)[:, :, None]  # (k, 2, side)
        col_ok = in_box[:, 0] & (cols >= 0) & (cols < width)
        row_ok = in_box[:, 1] & (rows >= 0) & (rows < height)
        wanted_cells = np.prod(last - first + 1, axis=1)
        self.cells_not_mapped += int((wanted_cells - col_ok.sum(1) * row_ok.sum(1)).sum())
        scale = 1.0 / sensor_grid.resolution
        dx = ((self.origin[0] + (cols + 0.5) * res) - poses[:, 0:1]) * scale  # (k, side) cells
        dy = ((self.origin[1] + (rows + 0.5) * res) - poses[:, 1:2]) * scale
        offset = half * scale
        c3, s3 = cos[:, None, None], sin[:, None, None]
        sx = np.floor(c3 * dx[:, None, :] + s3 * dy[:, :, None] + offset).astype(np.intp)
        sy = np.floor(c3 * dy[:, :, None] - s3 * dx[:, None, :] + offset).astype(np.intp)
        cells = sensor_grid.cells
        inside = (sx.view(np.uintp) < cells) & (sy.view(np.uintp) < cells)
        inside &= col_ok[:, None, :] & row_ok[:, :, None]
        reading, r, c = np.nonzero(inside)  # in reading order
        source = reading * (cells * cells) + sy[reading, r, c] * cells + sx[reading, r, c]
        target = rows[reading, r] * width + cols[reading, c]
        touched, column = np.unique(target, return_inverse=True)
        increments = np.zeros((k + 1, touched.shape[0]))
        flat = self.logodds.reshape(-1)
        increments[0] = flat[touched]
        increments[reading + 1, column] = lo.reshape(-1).take(source)
        running = np.cumsum(increments, axis=0)  # the sums fuse() makes while none is clamped
        limit = LOGODDS_LIMIT
        clamped = (running.max(axis=0) > limit) | (running.min(axis=0) < -limit)
        if clamped.any():
            sub = increments[:, clamped]
            y = sub[0].copy()
            kept = {}
            for i, step in enumerate(sub[1:]):
                y += step
                np.minimum(y, limit, out=y)
                np.maximum(y, -limit, out=y)
                if i in wanted:
                    kept[i] = y.copy()
            running[-1, clamped] = y
            for i, values in kept.items():
                running[i + 1, clamped] = values
        out = []
        if wanted:
            first_seen = np.full(touched.shape[0], k)
            np.minimum.at(first_seen, column, reading)
            for i in wanted:
                snapshot, known = self.logodds.copy(), self.known.copy()
                snapshot.reshape(-1)[touched] = running[i + 1]
                known.reshape(-1)[touched[first_seen <= i]] = True
                out.append((snapshot, known, self.origin.copy()))
        flat[touched] = running[-1]
        self.known.reshape(-1)[touched] = True
        return out

    def probabilities(self) -> FloatArray:
        """P(occupied) of every cell; 0.5 where nothing is known."""
        return probability(self.logodds)
