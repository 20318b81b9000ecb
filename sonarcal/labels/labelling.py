"""Sense-and-drive labels: a driven path and its collision as cells of the sensor grid.

Pure numpy, no I/O. The robot centre's path (a polyline in the sensor frame at the reading) frees
every cell it passes through — computed exactly as the supercover of each segment, not from the
cells of the odometry samples only; with the ``body`` footprint every cell the robot's disc sweeps
is freed. The cell of the contact point is the hit, and overrides free. Cells outside the grid are
ignored.

A label never depends on the last bits of a pose or a range: the path and the contact point are
first snapped to a lattice of ``SNAP_M`` (2⁻²⁰ m, about 1 µm), and every decision after that uses
only IEEE-exact arithmetic (+, −, ×, ÷, comparisons; squared distances, no ``hypot``), which gives
the same result on every CPU. A point on a cell boundary belongs to the cell above it (``floor``).
Two inputs that differ by a few ulps snap to the same lattice point unless they straddle a
half-lattice point, a chance of about 10⁻¹⁰ per coordinate.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid
from ..core.samples import FREE, HIT, UNKNOWN

FloatArray = NDArray[np.float64]
Footprint = Literal["center", "body"]

SNAP_M = 2.0**-20
"""The lattice (metres) label geometry is snapped to; a power of two, so snapping is exact."""


def snap(points: FloatArray) -> FloatArray:
    """``points`` (..., 2) metres rounded to the nearest multiple of ``SNAP_M``, ties to even."""
    return np.round(np.asarray(points, dtype=np.float64) / SNAP_M) * SNAP_M


def _liang_barsky(
    a: FloatArray, b: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Where segments a→b (..., 2) lie inside axis-aligned boxes [lo, hi] (..., 2), broadcast.

    Returns:
        ``(t0, t1, meets)``: the parameter interval of the part inside, and whether it is non-empty.
    """
    d = b - a
    shape = np.broadcast_shapes(a.shape[:-1], lo.shape[:-1])
    t0 = np.zeros(shape)
    t1 = np.ones(shape)
    meets = np.ones(shape, dtype=bool)
    for axis in (0, 1):
        da = d[..., axis]
        parallel = da == 0
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ta = (lo[..., axis] - a[..., axis]) / da
            tb = (hi[..., axis] - a[..., axis]) / da
        within = (a[..., axis] >= lo[..., axis]) & (a[..., axis] <= hi[..., axis])
        meets &= ~parallel | within
        t0 = np.where(parallel, t0, np.maximum(t0, np.minimum(ta, tb)))
        t1 = np.where(parallel, t1, np.minimum(t1, np.maximum(ta, tb)))
    return t0, t1, meets & (t0 <= t1)


def _crossings(u0: FloatArray, u1: FloatArray) -> tuple[NDArray[np.int64], FloatArray]:
    """Parameters t ∈ (0, 1) where segments u0→u1 (1-D, grid units) cross integer lines.

    Returns:
        ``(segment, t)``: the segment index of each crossing and its parameter.
    """
    low = np.minimum(u0, u1)
    high = np.maximum(u0, u1)
    first = np.floor(low).astype(np.int64) + 1
    count = np.maximum(np.ceil(high).astype(np.int64) - first, 0)
    segment = np.repeat(np.arange(u0.shape[0]), count)
    starts = np.cumsum(count) - count
    line = first[segment] + (np.arange(segment.shape[0]) - starts[segment])
    span = (u1 - u0)[segment]
    return segment, (line - u0[segment]) / span


def path_cells(path: FloatArray, grid: Grid) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Every cell of ``grid`` the polyline ``path`` passes through.

    Args:
        path: (m, 2) x, y in metres in the grid's frame; m ≥ 1 (one point marks its own cell).

    Returns:
        ``(row, col)``: unique cells, (c,) each.
    """
    path = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if path.shape[0] == 1:
        path = np.vstack([path, path])
    a, b = path[:-1], path[1:]
    box = np.full(2, grid.origin)
    t0, t1, keep = _liang_barsky(a, b, box, -box)
    u0 = (a + t0[:, None] * (b - a) - grid.origin)[keep] / grid.resolution
    u1 = (a + t1[:, None] * (b - a) - grid.origin)[keep] / grid.resolution
    n = u0.shape[0]
    seg_x, t_x = _crossings(u0[:, 0], u1[:, 0])
    seg_y, t_y = _crossings(u0[:, 1], u1[:, 1])
    segment = np.concatenate([np.arange(n), np.arange(n), seg_x, seg_y])
    t = np.concatenate([np.zeros(n), np.ones(n), t_x, t_y])
    order = np.lexsort((t, segment))
    segment, t = segment[order], t[order]
    same = segment[1:] == segment[:-1]
    # a point inside each piece between crossings, and the end points themselves
    mid_t = np.concatenate([0.5 * (t[1:] + t[:-1])[same], np.zeros(n), np.ones(n)])
    mid_seg = np.concatenate([segment[1:][same], np.arange(n), np.arange(n)])
    # cells straight from grid units: converting back to metres could round across a boundary
    cell = np.floor(u0[mid_seg] + mid_t[:, None] * (u1[mid_seg] - u0[mid_seg])).astype(np.int64)
    inside = ((cell >= 0) & (cell < grid.cells)).all(axis=1)
    flat = np.unique(cell[inside, 1] * grid.cells + cell[inside, 0])
    return flat // grid.cells, flat % grid.cells


def _point_box_distance2(points: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Squared distance of points (..., 2) to axis-aligned boxes [lo, hi] (..., 2), broadcast."""
    d = np.maximum(np.maximum(lo - points, 0.0), points - hi)
    return np.asarray(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1], dtype=np.float64)


def _point_segment_distance2(points: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Squared distance of points (..., 2) to segments a→b (..., 2), broadcast."""
    d = b - a
    length2 = np.sum(d * d, axis=-1)
    t = np.where(
        length2 > 0, np.sum((points - a) * d, axis=-1) / np.where(length2 > 0, length2, 1), 0
    )
    offset = points - (a + np.clip(t, 0.0, 1.0)[..., None] * d)
    return np.asarray(offset[..., 0] * offset[..., 0] + offset[..., 1] * offset[..., 1])


def swept_cells(path: FloatArray, radius: float, grid: Grid) -> NDArray[np.bool_]:
    """(cells, cells) mask of the cells a disc of ``radius`` metres touches moving along ``path``.

    A cell counts when its square comes closer than ``radius`` to the polyline (the swept capsule
    overlaps the cell over a positive area).
    """
    path = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if path.shape[0] == 1:
        path = np.vstack([path, path])
    res = grid.resolution
    lo_all = np.floor((path.min(axis=0) - radius - grid.origin) / res).astype(int)
    hi_all = np.floor((path.max(axis=0) + radius - grid.origin) / res).astype(int)
    cols = np.arange(max(lo_all[0], 0), min(hi_all[0], grid.cells - 1) + 1)
    rows = np.arange(max(lo_all[1], 0), min(hi_all[1], grid.cells - 1) + 1)
    mask = np.zeros((grid.cells, grid.cells), dtype=bool)
    if cols.size == 0 or rows.size == 0:
        return mask
    cc, rr = np.meshgrid(cols, rows)
    lo = np.stack([grid.origin + cc * res, grid.origin + rr * res], axis=-1)[..., None, :]
    hi = lo + res
    a = path[:-1]
    b = path[1:]
    # disjoint convex sets: the closest pair has a segment end point or a box corner in it
    distance2 = np.minimum(_point_box_distance2(a, lo, hi), _point_box_distance2(b, lo, hi))
    for corner in (
        lo,
        hi,
        np.concatenate([lo[..., :1], hi[..., 1:]], -1),
        np.concatenate([hi[..., :1], lo[..., 1:]], -1),
    ):
        distance2 = np.minimum(distance2, _point_segment_distance2(corner, a, b))
    crossing = _liang_barsky(a, b, lo, hi)[2]
    touched = ((distance2 < radius * radius) | crossing).any(axis=-1)
    mask[rr, cc] = touched
    return mask


def label_path(
    path: FloatArray,
    hit: FloatArray | None,
    grid: Grid,
    *,
    footprint: Footprint = "center",
    robot_radius: float = 0.25,
) -> NDArray[np.int8]:
    """The labels ``G_bin`` of one sample.

    Args:
        path: (m, 2) robot centre positions in metres in the sensor frame at the reading, in order.
        hit: (2,) contact point in the same frame, or None when the path ended without collision.
        grid: the sensor grid.
        footprint: ``center`` frees the cells the centre crosses, ``body`` those the disc sweeps.
        robot_radius: metres, for ``body``.

    Returns:
        (cells, cells) int8: -1 unknown, 0 free, 1 hit.
    """
    labels = np.full((grid.cells, grid.cells), UNKNOWN, dtype=np.int8)
    path = snap(path)
    if footprint == "body":
        labels[swept_cells(path, robot_radius, grid)] = FREE
    else:
        rows, cols = path_cells(path, grid)
        labels[rows, cols] = FREE
    if hit is not None:
        row, col, inside = grid.cell_index(snap(hit))
        if inside:
            labels[row, col] = HIT
    return labels
