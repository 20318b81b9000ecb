"""The run-time adaptation's own local map: a body-frame array, resampled at each keyframe.

The published local map (:mod:`sonarcal.maps.localmap`) keeps its evidence on the odom lattice, so
that it never compounds interpolation over the hundreds of moves between readings. The
adaptation reads its targets in the *sensor's* grid, and only at keyframes (readings at least half
a metre or half a radian apart), so it wants the opposite trade: a map aligned with the body, into
which a reading from a sensor mounted along the body's axes falls cell for cell and out of which its
targets come back cell for cell, resampled bilinearly (in log-odds) only when the robot has moved
to the next keyframe. On a lattice in ``odom``, 12–16 % of the cells of a reading turned by
0.3–1 rad come back from a neighbouring cell, and the adaptation found a quarter as many targets
(docs/convert.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from ..core.grid import Grid
from .fusion import LOGODDS_LIMIT, probability

FloatArray = NDArray[np.float64]
_SNAP = 1e-9  # resampling coordinates this close to whole cells are taken as whole cells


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


class KeyframeMap:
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
