"""The robot-centred local map of ``sonarcal convert``: an L × L window that moves with the robot.

The paper's representation is a grid centred on the robot, in its body frame, that cells leave
(forgotten) and enter (unknown) as the robot moves. Resampling a body-frame array at every move
would blur its evidence a little more each time (bilinearly: a kernel of variance f(1 − f) cells²
per axis and move, so after a hundred small moves a wall is several cells thick). Here the
evidence stays on the odom lattice of :mod:`sonarcal.maps.fusion`, in a buffer of B × B lattice
cells that is re-centred on the robot by whole cells (exact), and the body-frame map is *read out*
of it at each reading: body cell (r, c) takes the lattice cell its centre lies in. A reading's
evidence is placed once (nearest, as in the odom map) and read once (nearest, at most half a cell
diagonal away); nothing compounds, so the map depends on the readings and the current pose only, not
on the path between them.

**The window** the map remembers is the disc through the read-out's corners: the lattice cells
whose centre lies within ``L/√2 + WINDOW_MARGIN`` cells of the robot (the margin holds every cell
the read-out takes). A disc does not turn with the robot, so a rotation in place forgets nothing
(the paper's body-frame array would lose its corners at every turn and find them unknown on the
way back). A cell outside the window holds nothing: a reading adds only to window cells, and
after each move the cells that left are cleared, found in the crescent between the last and the
new disc (a move longer than :data:`RING_LIMIT` cells clears the whole buffer outside the disc).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid
from .fusion import LOGODDS_LIMIT, Footprints, percent_in_range, probability

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
WINDOW_MARGIN = 0.25  # cells beyond the read-out's corners that belong to the window
RING_LIMIT = 4.0  # cells: a move farther than this clears the whole buffer outside the window
SLACK = 16  # cells the robot may move from the buffer's centre before it is re-centred
READ_BLOCK_CELLS = 1 << 22  # read-out cells of the moves worked out together (int32)
_SLOP = 1e-6  # cells: the crescent's margin for rounding (its cells are then tested exactly)
_FIXED = 16  # bits of a cell in the read-out's fixed-point coordinates


@dataclass(frozen=True)
class _Moves:
    """k moves of the window, worked out together (cells; buffer indices at each move's origin).

    Attributes:
        pose: (k, 3) the body poses, m and rad; centre: (k, 2) the robot in lattice cells.
        origin: (k, 2) lattice col, row of buffer cell (0, 0) at each move.
        recentre: which moves shift the buffer to a new origin.
        clear_all: which moves clear the whole buffer outside the window (a jump).
        ring, ring_bounds: flat buffer cells to clear, move by move; where each move's start
            (k + 1).
        read: (k, L²) int32 flat buffer cell of each body cell (row-major).
    """

    pose: FloatArray
    centre: FloatArray
    origin: IntArray
    recentre: list[bool]
    clear_all: list[bool]
    ring: IntArray
    ring_bounds: list[int]
    read: NDArray[np.int32]


def _half_chords(y: FloatArray, radius: float) -> FloatArray:
    """Half the chord of a disc of ``radius`` at heights ``y`` from its centre (-1 off the disc)."""
    square = radius * radius - y * y
    return np.where(square >= 0, np.sqrt(np.maximum(square, 0.0)), -1.0)


def _ranges(start: IntArray, stop: IntArray) -> tuple[IntArray, IntArray]:
    """``(which, value)``: for each i, the integers start[i] ≤ value < stop[i], in order."""
    length = np.maximum(stop - start, 0)
    which = np.repeat(np.arange(start.shape[0]), length)
    offset = np.arange(which.shape[0]) - np.repeat(np.cumsum(length) - length, length)
    return which, start[which] + offset


class LocalMap:
    """The robot-centred map: evidence on a buffer of the odom lattice, read out in the body frame.

    Args:
        grid: the read-out's cells per side and resolution (the lattice's).

    Poses are ``(x, y, yaw)`` of the body in odom, metres and rad.
    """

    def __init__(self, grid: Grid) -> None:
        self.grid = grid
        n = grid.cells
        self.radius = n / math.sqrt(2.0) + WINDOW_MARGIN  # the window, cells
        self._reach = math.ceil(self.radius) + 1  # half the side of the window's box
        self.side = 2 * (self._reach + SLACK)
        size = self.side**2
        self._lo = np.zeros(size, dtype=np.float32)
        self._pct = np.full(size, -1, dtype=np.int8)  # percent, -1 unknown: the read-out's values
        self._offsets = np.arange(n) + 0.5 - n / 2.0  # body cell centres, cells
        self._origin: IntArray | None = None
        self._pose: FloatArray | None = None  # (3,) m, rad
        self._read: NDArray[np.int32] | None = None

    # -- the read-out at the current pose ------------------------------------------------------

    def values(self) -> NDArray[np.int8]:
        """(L, L) OccupancyGrid data: percent, -1 where unknown."""
        return self._readout(self._pct, -1)

    @property
    def logodds(self) -> NDArray[np.float32]:
        """(L, L) summed evidence (0 where unknown)."""
        return self._readout(self._lo, 0)

    @property
    def known(self) -> NDArray[np.bool_]:
        """(L, L) cells a reading covered since they entered the window."""
        return self.values() >= 0

    def probabilities(self) -> FloatArray:
        """(L, L) P(occupied); 0.5 where nothing is known."""
        return probability(self.logodds)

    def _readout(self, layer: NDArray[Any], empty: float) -> NDArray[Any]:
        n = self.grid.cells
        if self._read is None:
            return np.full((n, n), empty, dtype=layer.dtype)
        return layer.take(self._read).reshape(n, n)

    # -- moving and fusing ---------------------------------------------------------------------

    def move_to(self, pose: FloatArray) -> None:
        """Follow the robot to ``pose`` (3,): cells that leave the window are forgotten."""
        moves = self._moves(np.asarray(pose, dtype=np.float64)[None])
        self._move(moves, 0)

    def fuse(
        self, evidence: FloatArray, footprints: Footprints, poses: FloatArray
    ) -> NDArray[np.int8]:
        """k readings in order: move to each body pose (k, 3), add its evidence (k, c, c) over its
        footprint (the lattice cells of :class:`~sonarcal.maps.fusion.Footprints`, those in the
        window).

        Returns:
            (k, L, L) int8 the read-out after each reading (percent, -1 unknown).
        """
        poses = np.asarray(poses, dtype=np.float64)
        k, n = poses.shape[0], self.grid.cells
        out = np.empty((k, n * n), dtype=np.int8)
        step = max(1, READ_BLOCK_CELLS // (n * n))  # the moves' read-out cells: ≤ 16 MB at once
        for start in range(0, k, step):
            part = slice(start, min(start + step, k))
            self._fuse_part(evidence[part], footprints.part(part), poses[part], out[part])
        return out.reshape(k, n, n)

    def _fuse_part(
        self,
        evidence: FloatArray,
        footprints: Footprints,
        poses: FloatArray,
        out: NDArray[np.int8],
    ) -> None:
        moves = self._moves(poses)
        reading, target, source = self._targets(footprints, moves)
        values = evidence.reshape(-1).take(reading * evidence[0].size + source).astype(np.float32)
        bounds = np.searchsorted(reading, np.arange(poses.shape[0] + 1)).tolist()
        for i in range(poses.shape[0]):
            self._move(moves, i)
            self._add(target[bounds[i] : bounds[i + 1]], values[bounds[i] : bounds[i + 1]])
            self._pct.take(moves.read[i], out=out[i])

    def _add(self, target: IntArray, evidence: NDArray[np.float32]) -> None:
        lo = self._lo.take(target)
        lo += evidence
        np.minimum(lo, LOGODDS_LIMIT, out=lo)  # ufuncs: np.clip costs 10 µs a call
        np.maximum(lo, -LOGODDS_LIMIT, out=lo)
        self._lo[target] = lo
        self._pct[target] = percent_in_range(lo, clamped=True)

    def _move(self, moves: _Moves, i: int) -> None:
        if moves.recentre[i]:
            self._recentre(moves.origin[i])
        if moves.clear_all[i]:
            self._clear_outside(moves.centre[i])
        elif moves.ring_bounds[i] < moves.ring_bounds[i + 1]:
            self._clear(moves.ring[moves.ring_bounds[i] : moves.ring_bounds[i + 1]])
        self._pose = moves.pose[i]
        self._read = moves.read[i]

    def _clear(self, cells: IntArray | NDArray[np.bool_]) -> None:
        self._lo[cells] = 0.0
        self._pct[cells] = -1

    def _recentre(self, origin: IntArray) -> None:
        """Shift the buffer by whole cells so that its cell (0, 0) is lattice cell ``origin``."""
        old, self._origin = self._origin, origin.copy()
        if old is None:
            return
        dx, dy = (int(v) for v in origin - old)
        side = self.side
        if abs(dx) >= side or abs(dy) >= side:  # nothing of the old buffer is in the new one
            self._clear(np.ones(side * side, dtype=bool))
            return
        for layer, empty in ((self._lo, 0.0), (self._pct, -1)):
            grid = layer.reshape(side, side)
            kept = grid[max(dy, 0) : side + min(dy, 0), max(dx, 0) : side + min(dx, 0)].copy()
            grid[...] = empty
            grid[max(-dy, 0) : side + min(-dy, 0), max(-dx, 0) : side + min(-dx, 0)] = kept

    def _clear_outside(self, centre: FloatArray) -> None:
        assert self._origin is not None
        index = np.arange(self.side) + 0.5
        x, y = index + (self._origin[0] - centre[0]), index + (self._origin[1] - centre[1])
        self._clear((x[None, :] ** 2 + y[:, None] ** 2 > self.radius**2).reshape(-1))

    def _outside(self, col: IntArray, row: IntArray, centre: FloatArray) -> NDArray[np.bool_]:
        """Lattice cells (m,) outside the windows around centres (m, 2) cells."""
        x, y = col + 0.5 - centre[:, 0], row + 0.5 - centre[:, 1]
        return x * x + y * y > self.radius**2

    def _targets(
        self, footprints: Footprints, moves: _Moves
    ) -> tuple[IntArray, IntArray, IntArray]:
        """``(reading, flat buffer cell, source)`` of the footprint cells inside each window."""
        r = footprints.reading
        shift = moves.origin[:, 1] * self.side + moves.origin[:, 0]  # (k,) flat cell of origin
        flat = footprints.row * self.side + footprints.col - shift[r]
        if not self._partly_outside(footprints, moves.centre).any():
            return r, flat, footprints.source
        keep = ~self._outside(footprints.col, footprints.row, moves.centre[r])
        return r[keep], flat[keep], footprints.source[keep]

    def _partly_outside(self, footprints: Footprints, centre: FloatArray) -> NDArray[np.bool_]:
        """(k,) which readings' footprint boxes have a cell outside their windows (centres (k, 2)
        cells): the box's farthest cell centre, by the same float operations as
        :meth:`_outside` (which are monotonic, so no nearer cell can be outside)."""
        near = footprints.first + 0.5 - centre
        far = footprints.last + 0.5 - centre
        x, y = np.maximum(np.abs(near), np.abs(far)).T
        outside: NDArray[np.bool_] = x * x + y * y > self.radius**2
        return outside

    def _moves(self, poses: FloatArray) -> _Moves:
        """Work out k moves to poses (k, 3) m, from the current pose."""
        res = self.grid.resolution
        centre = poses[:, :2] / res
        origin = self._origins(centre)
        last = np.full((1, 2), np.nan) if self._pose is None else self._pose[None, :2] / res
        before = np.vstack([last, centre[:-1]])
        step = np.hypot(*(centre - before).T)
        clear_all = ~(step <= RING_LIMIT)  # NaN (the first pose) too
        previous = np.vstack(
            [np.full((1, 2), -1) if self._origin is None else self._origin, origin[:-1]]
        )
        recentre = (origin != previous).any(axis=1)
        recentre[0] |= self._origin is None  # the first move places the buffer
        ring, bounds = self._crescents(centre, before, origin, ~clear_all & (step > 0))
        return _Moves(
            poses,
            centre,
            origin,
            recentre.tolist(),
            clear_all.tolist(),
            ring,
            bounds.tolist(),
            self._reads(poses, origin),
        )

    def _origins(self, centre: FloatArray) -> IntArray:
        """(k, 2) the buffer's origin at each pose: kept while the window's box fits in it."""
        origin = None if self._origin is None else self._origin.tolist()
        out = np.empty((centre.shape[0], 2), dtype=np.int64)
        reach, side = self._reach, self.side
        for i, (x, y) in enumerate(centre.tolist()):
            if origin is None or not (
                origin[0] <= x - reach
                and x + reach < origin[0] + side
                and origin[1] <= y - reach
                and y + reach < origin[1] + side
            ):
                origin = [math.floor(x) - side // 2, math.floor(y) - side // 2]
            out[i] = origin
        return out

    def _crescents(
        self, centre: FloatArray, before: FloatArray, origin: IntArray, moved: NDArray[np.bool_]
    ) -> tuple[IntArray, IntArray]:
        """The flat buffer cells each move may have left behind: on the rows of the last window,
        its chord less the new window's (each widened by :data:`_SLOP` against rounding), then
        those outside the new window."""
        k = centre.shape[0]
        which = np.flatnonzero(moved)
        reach = self.radius + _SLOP
        move, row = _ranges(
            np.ceil(before[which, 1] - reach - 0.5).astype(np.int64),
            np.floor(before[which, 1] + reach - 0.5).astype(np.int64) + 1,
        )
        which = which[move]
        y = row + 0.5
        old = _half_chords(y - before[which, 1], reach)
        new = _half_chords(y - centre[which, 1], self.radius - _SLOP)
        old_x, new_x = before[which, 0] - 0.5, centre[which, 0] - 0.5  # x of centres: col + 0.5
        a0, a1 = np.ceil(old_x - old), np.floor(old_x + old) + 1  # [a0, a1) the old chord
        b0, b1 = np.ceil(new_x - new), np.floor(new_x + new) + 1  # [b0, b1) surely inside
        hollow = (new >= 0) & (b0 < b1)
        starts = np.stack([a0, np.where(hollow, np.maximum(b1, a0), a1)], axis=1).reshape(-1)
        stops = np.stack([np.where(hollow, np.minimum(b0, a1), a1), a1], axis=1).reshape(-1)
        segment, col = _ranges(starts.astype(np.int64), stops.astype(np.int64))
        which, row = which[segment // 2], row[segment // 2]
        left = self._outside(col, row, centre[which])
        which, col, row = which[left], col[left], row[left]
        col, row = col - origin[which, 0], row - origin[which, 1]
        stored = (col >= 0) & (col < self.side) & (row >= 0) & (row < self.side)
        flat = row[stored] * self.side + col[stored]
        return flat, np.searchsorted(which[stored], np.arange(k + 1)).astype(np.int64)

    def _reads(self, poses: FloatArray, origin: IntArray) -> NDArray[np.int32]:
        """(k, L²) the buffer cell each body cell centre lies in, at each pose (fixed point:
        the two rounded terms put a centre within 2⁻¹⁶ cells of a lattice line in either cell)."""
        res, n = self.grid.resolution, self.grid.cells
        cos, sin = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        cos = np.where(np.abs(cos) < 1e-12, 0.0, cos)[:, None]  # quarter turns read exactly
        sin = np.where(np.abs(sin) < 1e-12, 0.0, sin)[:, None]
        rel = poses[:, :2] / res - origin
        scale, o = float(1 << _FIXED), self._offsets[None, :]

        def fixed(value: FloatArray) -> NDArray[np.int32]:
            return np.rint(value * scale).astype(np.int32)

        col = fixed(rel[:, 0:1] + cos * o)[:, None, :] - fixed(sin * o)[:, :, None]
        row = fixed(rel[:, 1:2] + sin * o)[:, None, :] + fixed(cos * o)[:, :, None]
        col >>= _FIXED
        row >>= _FIXED
        row *= self.side
        row += col
        return row.reshape(-1, n * n)
