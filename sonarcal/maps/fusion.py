"""Fusing sensor grids into occupancy maps, in log-odds with prior 0.5 (independent opinions).

Pure numpy, no I/O. Each reading adds its evidence (log-odds, e.g. ``logit(p)`` of its sensor
grid ``P(c | s)``; a 0.5 cell adds nothing) to the map cells it covers. Probabilities are clipped to
``[READING_CLIP, 1 − READING_CLIP]`` before the logit, so one reading moves a cell by at most
±2.94, and the sum is clamped to ``±LOGODDS_LIMIT`` (p in [0.01, 0.99]) after every reading so
that a map can still change its mind.

Both maps of ``convert`` live on one **lattice** in the ``odom`` frame: cell ``(col, row)`` covers
``[col·res, (col + 1)·res) × [row·res, (row + 1)·res)``. A sensor grid cell covers a lattice cell
when the lattice cell's centre lies in it (nearest lookup); :class:`Footprints` finds those cells
for a batch of readings once, for every map that fuses them.

- :class:`OdomMap`: the lattice cells the sensor saw, in an array that grows in blocks of
  :data:`GROW_BLOCK` cells up to ``max_cells`` per side (then cells beyond are not mapped, and
  counted).
- :class:`~sonarcal.maps.localmap.LocalMap`: the robot-centred window, read out in ``base_link``.

docs/convert.md has the equations and the memory bounds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
READING_CLIP = 0.05
LOGODDS_LIMIT = float(np.log(0.99 / 0.01))
GROW_BLOCK = 64
FUSE_BLOCK = 64  # readings whose footprints are found (and fused into the odom map) together


def logodds(probability: FloatArray) -> FloatArray:
    """``log(p / (1 − p))`` of probabilities clipped to [READING_CLIP, 1 − READING_CLIP]."""
    p = np.clip(np.asarray(probability, dtype=np.float64), READING_CLIP, 1.0 - READING_CLIP)
    return np.log(p / (1.0 - p))


def probability(lo: NDArray[np.floating]) -> FloatArray:
    """Inverse of :func:`logodds` (without the clip), float64."""
    return 1.0 / (1.0 + np.exp(-np.asarray(lo, dtype=np.float64)))


_PERCENT_STEPS = 1 << 14
_PERCENT_LOOKUP = np.rint(  # percent at 2¹⁴ + 1 steps over ±LOGODDS_LIMIT
    probability(np.linspace(-LOGODDS_LIMIT, LOGODDS_LIMIT, _PERCENT_STEPS + 1)) * 100.0
).astype(np.int8)
_PERCENT_SCALE = np.float64(_PERCENT_STEPS / (2.0 * LOGODDS_LIMIT))
_PERCENT_OFFSET = np.float64(LOGODDS_LIMIT * _PERCENT_SCALE + 0.5)
_PERCENT_AFFINE: dict[np.dtype[Any], tuple[np.floating[Any], np.floating[Any]]] = {
    np.dtype(np.float32): (np.float32(_PERCENT_SCALE), np.float32(_PERCENT_OFFSET)),
    np.dtype(np.float64): (_PERCENT_SCALE, _PERCENT_OFFSET),
}  # (scale, offset) in the maps' float types, converted once (not at every call)


def percent_in_range(lo: NDArray[np.floating], *, clamped: bool = False) -> NDArray[np.int8]:
    """Probability in percent (int8) of log-odds within ±LOGODDS_LIMIT, through a table of
    2¹⁴ + 1 steps (a step is 5.6e-4 in log-odds, at most 0.014 percentage points).

    ``clamped``: the values were just clamped to ±LOGODDS_LIMIT, so the table's index needs no
    bound (a float32 bound rounds up by < 1e-7, which truncation absorbs).
    """
    affine = _PERCENT_AFFINE.get(lo.dtype)
    if affine is None:  # another float type
        affine = (lo.dtype.type(_PERCENT_SCALE), lo.dtype.type(_PERCENT_OFFSET))
    scale, offset = affine
    scaled: NDArray[np.floating] = lo * scale
    scaled += offset  # + 0.5: truncation rounds
    index = scaled.astype(np.int32)
    if not clamped:
        np.minimum(index, _PERCENT_STEPS, out=index)  # ufuncs: np.clip costs 10 µs a call
        np.maximum(index, 0, out=index)
    values: NDArray[np.int8] = _PERCENT_LOOKUP.take(index)
    return values


def running_sums(increments: FloatArray) -> FloatArray:
    """(n, m) the cumulative sums of ``increments`` (n, m) down the rows, as ``np.cumsum(axis=0)``
    bit for bit but a row at a time (numpy's goes a column at a time, 4× slower)."""
    sums = np.empty_like(increments)
    sums[0] = increments[0]
    for t in range(1, increments.shape[0]):
        np.add(sums[t - 1], increments[t], out=sums[t])
    return sums


def _floor_int32(values: FloatArray, offset: float) -> NDArray[np.int32]:
    """``floor(values + offset)`` as int32 (in place in ``values``; converting to int32 is about
    twice as fast as to int64)."""
    values += offset
    return np.floor(values, out=values).astype(np.int32)


@dataclass(frozen=True)
class Footprints:
    """The lattice cells k readings cover, in reading order.

    Attributes:
        reading: (m,) the reading of each covered cell (ascending).
        col, row: (m,) its lattice cell.
        source: (m,) its cell of the reading's sensor grid, flat (row · c + col).
        first, last: (k, 2) col, row of the corners of each reading's bounding box (inclusive).
    """

    reading: IntArray
    col: IntArray
    row: IntArray
    source: IntArray
    first: IntArray
    last: IntArray

    @property
    def count(self) -> int:
        """k, the readings."""
        return int(self.first.shape[0])

    def part(self, readings: slice) -> Footprints:
        """The footprints of readings ``start:stop`` (renumbered from 0)."""
        start, stop, _ = readings.indices(self.count)
        if start == 0 and stop == self.count:
            return self
        cells = slice(*np.searchsorted(self.reading, [start, stop]).tolist())
        return Footprints(
            self.reading[cells] - start,
            self.col[cells],
            self.row[cells],
            self.source[cells],
            self.first[start:stop],
            self.last[start:stop],
        )

    @classmethod
    def of(cls, sensor_poses: FloatArray, sensor_grid: Grid, resolution: float) -> Footprints:
        """The footprints of readings from sensors at ``sensor_poses`` (k, 3) in the lattice's
        frame; ``resolution`` is the lattice's (metres)."""
        poses = np.asarray(sensor_poses, dtype=np.float64).reshape(-1, 3)
        cos, sin = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        half = sensor_grid.half_extent
        reach = half * (np.abs(cos) + np.abs(sin))  # half the side of each footprint's box
        first = np.floor((poses[:, :2] - reach[:, None]) / resolution).astype(np.int64)
        last = np.floor((poses[:, :2] + reach[:, None]) / resolution).astype(np.int64)
        side = int((last - first).max(initial=0)) + 1
        steps = np.arange(side)
        cols = first[:, 0:1] + steps  # (k, side) lattice columns of each reading's box
        rows = first[:, 1:2] + steps
        in_box = steps <= (last - first)[:, :, None]  # (k, 2, side)
        scale = resolution / sensor_grid.resolution
        offset = half / sensor_grid.resolution
        dx = (cols + 0.5) * scale - poses[:, 0:1] / sensor_grid.resolution  # sensor cells
        dy = (rows + 0.5) * scale - poses[:, 1:2] / sensor_grid.resolution
        c2, s2 = cos[:, None], sin[:, None]  # the rotation's products are separable: (k, side)
        sx = _floor_int32((c2 * dx)[:, None, :] + (s2 * dy)[:, :, None], offset)  # (k, r, c)
        sy = _floor_int32((c2 * dy)[:, :, None] - (s2 * dx)[:, None, :], offset)
        cells = sensor_grid.cells
        inside = (sx.view(np.uint32) < cells) & (sy.view(np.uint32) < cells)
        inside &= in_box[:, 0, None, :] & in_box[:, 1, :, None]
        flat = np.flatnonzero(inside)  # (reading · side + r) · side + c
        line = flat // side  # reading · side + r
        reading = line // side
        return cls(
            reading,
            cols.reshape(-1).take(flat - (line - reading) * side),  # reading · side + c
            rows.reshape(-1).take(line),
            (sy * cells + sx).reshape(-1).take(flat).astype(np.int64),
            first,
            last,
        )


@dataclass
class OdomMap:
    """A map in the ``odom`` frame that grows to cover what the sensor saw.

    ``origin`` is the lower-left corner of cell (0, 0) in odom, metres, a lattice corner; the
    arrays grow in blocks of :data:`GROW_BLOCK` cells and at most to ``max_cells`` per side (14
    bytes a cell: float64 log-odds, a known flag, the OccupancyGrid values kept up to date, and
    the fusion's scratch slots; at most 235 MB at the default 4096).
    """

    resolution: float
    max_cells: int = 4096
    origin: FloatArray = field(default_factory=lambda: np.zeros(2))
    logodds: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    known: NDArray[np.bool_] = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    values: NDArray[np.int8] = field(default_factory=lambda: np.zeros((0, 0), dtype=np.int8))
    cells_not_mapped: int = 0
    _slots: NDArray[np.int32] = field(default_factory=lambda: np.zeros(0, np.int32), repr=False)

    def _cover(self, lo: FloatArray, hi: FloatArray) -> None:
        """Grow so that the box [lo, hi] (metres, odom) is inside, within ``max_cells``."""
        res = self.resolution
        if self.logodds.size == 0:
            self.origin = np.floor(lo / res / GROW_BLOCK) * GROW_BLOCK * res
            self.logodds = np.zeros((GROW_BLOCK, GROW_BLOCK))
            self.known = np.zeros((GROW_BLOCK, GROW_BLOCK), dtype=bool)
            self.values = np.full((GROW_BLOCK, GROW_BLOCK), -1, dtype=np.int8)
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
        self.values = np.pad(self.values, pad, constant_values=-1)
        self.origin = self.origin - grow_lo * res

    def fuse(self, sensor_logodds: FloatArray, sensor_grid: Grid, sensor_pose: FloatArray) -> None:
        """Add one reading's evidence (c, c) from a sensor at ``sensor_pose`` (3,) in odom."""
        self.fuse_many(sensor_logodds[None], sensor_grid, np.asarray(sensor_pose)[None])

    def fuse_many(
        self,
        sensor_logodds: FloatArray,
        sensor_grid: Grid,
        sensor_poses: FloatArray,
        *,
        snapshots: Sequence[int] = (),
    ) -> list[tuple[NDArray[np.int8], FloatArray]]:
        """:meth:`fuse` of k readings (k, c, c) at poses (k, 3), in order, vectorised.

        Returns:
            For each index in ``snapshots`` (ascending): ``(values, origin)`` of the map right
            after that reading (:attr:`values`, the OccupancyGrid data).
        """
        wanted = sorted(snapshots)
        out: list[tuple[NDArray[np.int8], FloatArray]] = []
        for start in range(0, sensor_poses.shape[0], FUSE_BLOCK):
            part = slice(start, start + FUSE_BLOCK)
            footprints = Footprints.of(sensor_poses[part], sensor_grid, self.resolution)
            local = [i - start for i in wanted if start <= i < start + FUSE_BLOCK]
            out += self.fuse_footprints(sensor_logodds[part], footprints, snapshots=local)
        return out

    def fuse_footprints(
        self, lo: FloatArray, footprints: Footprints, *, snapshots: Sequence[int] = ()
    ) -> list[tuple[NDArray[np.int8], FloatArray]]:
        """Fuse k readings' evidence (k, c, c) over their :class:`Footprints`, in order.

        The sums equal fusing the readings one by one bit for bit: they are accumulated in
        reading order, and the cells whose running sum leaves ``±LOGODDS_LIMIT`` are clamped
        reading by reading. The map grows once, to cover every footprint's box.

        Returns:
            As :meth:`fuse_many`.
        """
        k = footprints.count
        if k == 0:
            return []
        wanted = sorted(snapshots)
        res = self.resolution
        low, high = footprints.first * res, (footprints.last + 1) * res
        if self.logodds.size == 0:
            self._cover(low[0], high[0])  # the first reading sets the block alignment
        self._cover(low.min(axis=0), high.max(axis=0))
        height, width = self.logodds.shape
        corner = np.rint(self.origin / res).astype(np.int64)  # lattice cell of array cell (0, 0)
        cols, rows = footprints.col - corner[0], footprints.row - corner[1]
        ok = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
        self.cells_not_mapped += int(np.count_nonzero(~ok))
        reading = footprints.reading[ok]
        source = reading * lo[0].size + footprints.source[ok]
        target = rows[ok] * width + cols[ok]
        touched, column = self._columns(target)
        increments = np.zeros((k + 1, touched.shape[0]))
        flat = self.logodds.reshape(-1)
        increments[0] = flat[touched]
        at = (reading + 1) * touched.shape[0] + column  # flat: 2-D fancy indexing is 2× slower
        increments.reshape(-1)[at] = lo.reshape(-1).take(source)
        running = running_sums(increments)  # the sums fusing one by one makes, unclamped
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
        out = self._snapshots(wanted, touched, (reading, column), running) if wanted else []
        flat[touched] = running[-1]
        self.known.reshape(-1)[touched] = True
        self.values.reshape(-1)[touched] = percent_in_range(running[-1])
        return out

    def _snapshots(
        self,
        wanted: list[int],
        touched: IntArray,
        covers: tuple[IntArray, NDArray[np.int32]],
        running: FloatArray,
    ) -> list[tuple[NDArray[np.int8], FloatArray]]:
        """``(values, origin)`` after each reading of ``wanted``: the values before the batch, and
        the running sums (k + 1, t) of the ``touched`` cells (t,) seen by then; ``covers`` is
        (reading, column) of each footprint cell."""
        seen = np.zeros((running.shape[0] - 1, touched.shape[0]), dtype=bool)
        seen.reshape(-1)[covers[0] * touched.shape[0] + covers[1]] = True  # flat: 2× faster
        first_seen = seen.argmax(axis=0)  # the first reading that covers each touched cell
        out = []
        for i in wanted:
            now = first_seen <= i
            snapshot = self.values.copy()
            snapshot.reshape(-1)[touched[now]] = percent_in_range(running[i + 1, now])
            out.append((snapshot, self.origin.copy()))
        return out

    def _columns(self, target: IntArray) -> tuple[IntArray, NDArray[np.int32]]:
        """``(touched, column)``: the distinct flat cells of ``target`` (m,) and, for each entry,
        its place among them; like ``np.unique(return_inverse=True)`` without the sort, through a
        slot per map cell (8× faster on a batch's 16k footprint cells)."""
        if self._slots.shape[0] != self.logodds.size:
            self._slots = np.full(self.logodds.size, -1, dtype=np.int32)
        slots, order = self._slots, np.arange(target.shape[0], dtype=np.int32)
        slots[target] = order  # one entry per cell wins
        touched = target[slots.take(target) == order]
        slots[touched] = np.arange(touched.shape[0], dtype=np.int32)
        column = slots.take(target)
        slots[touched] = -1
        return touched, column

    def probabilities(self) -> FloatArray:
        """P(occupied) of every cell; 0.5 where nothing is known."""
        return probability(self.logodds)
