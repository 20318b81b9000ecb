"""Vectorised 2-D primitives: rays, swept discs, distances, polygons and grid cells vs segments.

Segments are ``(m, 4)`` arrays of ``x0, y0, x1, y1`` in metres. Every function works on all rays,
discs or points against all segments at once (no Python loop over either).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

TOUCH = 1e-9
"""Distances below this (m) count as touching: a disc that starts this close moving inwards hits."""


def _cross(ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray) -> FloatArray:
    return ax * by - ay * bx


def ray_segment_hits(
    origins: FloatArray, directions: FloatArray, segments: FloatArray
) -> FloatArray:
    """Distance along every ray to every segment.

    Args:
        origins: (r, 2) ray origins, m.
        directions: (r, 2) unit directions.
        segments: (m, 4) x0, y0, x1, y1, m.

    Returns:
        (r, m) distance ``t > 0`` from the origin to the crossing, ``inf`` where the ray misses
        (parallel segments count as missed).
    """
    ax, ay = segments[:, 0], segments[:, 1]
    ex, ey = segments[:, 2] - ax, segments[:, 3] - ay
    wx = ax[None, :] - origins[:, 0:1]
    wy = ay[None, :] - origins[:, 1:2]
    dx, dy = directions[:, 0:1], directions[:, 1:2]
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = _cross(wx, wy, ex, ey) / denom
        u = _cross(wx, wy, dx, dy) / denom
    hit = (t > TOUCH) & (u >= 0.0) & (u <= 1.0)
    return np.where(hit, t, np.inf)


def first_hits(
    origins: FloatArray,
    directions: FloatArray,
    segments: FloatArray,
    *,
    exclude: IntArray | None = None,
) -> tuple[FloatArray, IntArray]:
    """The nearest segment along every ray.

    Args:
        origins, directions: (r, 2) as in :func:`ray_segment_hits`.
        segments: (m, 4).
        exclude: (r,) a segment index each ray ignores (e.g. the one it reflected from), or -1.

    Returns:
        ``(t, index)``: (r,) distance in m (``inf`` for none) and (r,) segment index (-1 for none).
    """
    t = ray_segment_hits(origins, directions, segments)
    if exclude is not None:
        rows = np.nonzero(exclude >= 0)[0]
        t[rows, exclude[rows]] = np.inf
    if t.shape[1] == 0:
        return np.full(t.shape[0], np.inf), np.full(t.shape[0], -1, dtype=np.int64)
    index = np.argmin(t, axis=1)
    best = np.take_along_axis(t, index[:, None], axis=1)[:, 0]
    return best, np.where(np.isfinite(best), index, -1).astype(np.int64)


@dataclass(frozen=True, eq=False)
class SegmentTable:
    """Per-segment quantities that collision tests reuse (computed once per world)."""

    ax: FloatArray  # (m,) start x, m
    ay: FloatArray  # (m,) start y, m
    ux: FloatArray  # (m,) unit direction x
    uy: FloatArray  # (m,) unit direction y
    length: FloatArray  # (m,) m
    end_x: FloatArray  # (2m,) x of all end points (starts, then ends), m
    end_y: FloatArray  # (2m,)

    @classmethod
    def from_segments(cls, segments: FloatArray) -> SegmentTable:
        """The table of (m, 4) segments (zero-length ones act through their end points only)."""
        seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
        ex, ey = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
        length = np.hypot(ex, ey)
        safe = np.where(length > 0, length, 1.0)
        return cls(
            ax=seg[:, 0].copy(),
            ay=seg[:, 1].copy(),
            ux=ex / safe,
            uy=ey / safe,
            length=length,
            end_x=np.concatenate([seg[:, 0], seg[:, 2]]),
            end_y=np.concatenate([seg[:, 1], seg[:, 3]]),
        )


def swept_disc_contact(
    starts: FloatArray,
    directions: FloatArray,
    lengths: FloatArray,
    radius: float,
    segments: FloatArray | SegmentTable,
) -> tuple[FloatArray, FloatArray]:
    """First contact of discs moving along straight lines with any segment.

    A disc of ``radius`` with its centre at ``starts + s · directions`` for ``s`` in
    ``[0, lengths]`` touches a segment first at the smallest ``s`` where its distance to the
    segment equals ``radius``: either at the segment's interior (the centre meets the line offset by
    ``radius``) or at one of its end points (the centre meets a circle of ``radius`` around it).
    Only approaching motion counts: a disc that starts touching (within :data:`TOUCH`) and moves
    away is free; one that starts overlapping and moves inwards touches at ``s = 0``.

    Args:
        starts: (s, 2) centres at the start, m.
        directions: (s, 2) unit directions of motion.
        lengths: (s,) distance to travel, m.
        radius: disc radius, m.
        segments: (m, 4), or their :class:`SegmentTable`.

    Returns:
        ``(distance, contact)``: (s,) travel to the first contact in ``[0, lengths]``, ``inf`` if
        none; (s, 2) the contact point on the segment (= on the disc's perimeter), NaN if none.
    """
    tab = segments if isinstance(segments, SegmentTable) else SegmentTable.from_segments(segments)
    n, m = starts.shape[0], tab.ax.shape[0]
    if m == 0:
        return np.full(n, np.inf), np.full((n, 2), np.nan)
    px, py = starts[:, 0:1], starts[:, 1:2]
    dx, dy = directions[:, 0:1], directions[:, 1:2]
    length = lengths[:, None]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # interiors: signed distance d0 along the normal (-uy, ux), approach rate du
        relx, rely = px - tab.ax, py - tab.ay
        d0 = rely * tab.ux - relx * tab.uy
        du = dy * tab.ux - dx * tab.uy
        s_int = np.maximum((np.abs(d0) - radius) / np.abs(du), 0.0)
        foot = relx * tab.ux + rely * tab.uy + s_int * (dx * tab.ux + dy * tab.uy)
        ok = (d0 * du < 0.0) & (s_int <= length) & (foot >= 0.0) & (foot <= tab.length)
        s_int[~ok] = np.inf
        # end points: entry root of |p + s d - E| = r
        qx, qy = px - tab.end_x, py - tab.end_y
        b = qx * dx + qy * dy
        c = qx * qx + qy * qy - radius * radius
        disc = b * b - c
        s_end = -b - np.sqrt(disc)
        s_end[c <= 2.0 * radius * TOUCH] = 0.0
        s_end[~((b < 0.0) & (disc >= 0.0) & (s_end <= length))] = np.inf
    every = np.concatenate([s_int, s_end], axis=1)
    index = np.argmin(every, axis=1)
    rows = np.arange(n)
    distance = every[rows, index]
    contact = np.full((n, 2), np.nan)
    at_end = np.isfinite(distance) & (index >= m)
    inner = np.isfinite(distance) & (index < m)
    k = index[at_end] - m
    contact[at_end, 0], contact[at_end, 1] = tab.end_x[k], tab.end_y[k]
    k = index[inner]
    along = foot[rows[inner], k]
    contact[inner, 0] = tab.ax[k] + along * tab.ux[k]
    contact[inner, 1] = tab.ay[k] + along * tab.uy[k]
    return distance, contact


def point_segment_distance(points: FloatArray, segments: FloatArray) -> FloatArray:
    """(p, m) distance in m from every point (p, 2) to every segment (m, 4)."""
    ax, ay = segments[:, 0], segments[:, 1]
    ex, ey = segments[:, 2] - ax, segments[:, 3] - ay
    len2 = ex * ex + ey * ey
    relx = points[:, 0:1] - ax
    rely = points[:, 1:2] - ay
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = np.clip((relx * ex + rely * ey) / len2, 0.0, 1.0)
    t = np.where(len2 > 0.0, t, 0.0)
    return np.asarray(np.hypot(relx - t * ex, rely - t * ey))


def inside_polygons(
    points: FloatArray, segments: FloatArray, polygon: IntArray, n_polygons: int
) -> BoolArray:
    """Even-odd point-in-polygon test of points against closed polygons given by their edges.

    Args:
        points: (p, 2), m.
        segments: (m, 4) edges.
        polygon: (m,) index of the polygon each edge belongs to, in ``[0, n_polygons)``; edges with
            any other value (e.g. -1 for open walls) are ignored.
        n_polygons: number of polygons.

    Returns:
        (p, n_polygons) True where the point lies inside.
    """
    y0, y1 = segments[:, 1], segments[:, 3]
    x0, x1 = segments[:, 0], segments[:, 2]
    py, px = points[:, 1:2], points[:, 0:1]
    straddle = (y0 > py) != (y1 > py)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x_cross = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
    crossing = straddle & (x_cross > px)
    member = (polygon[:, None] == np.arange(n_polygons)[None, :]).astype(np.int64)
    counts = crossing.astype(np.int64) @ member
    return np.asarray(counts % 2 == 1)


def supercover_cells(
    segments: FloatArray, origin: FloatArray, resolution: float, shape: tuple[int, int]
) -> tuple[IntArray, IntArray]:
    """Every grid cell whose closed square a segment touches (the segments' supercover).

    The grid has ``shape = (rows, cols)`` square cells of ``resolution`` m, cell ``[0, 0]`` with
    its lower-left corner at ``origin`` (x, y), rows along y. A segment running along a grid line
    covers the cells on both sides; one passing through a grid corner covers all four. Points closer
    than 1e-9 cells to a grid line count as on it.

    Returns:
        ``(row, col)`` index arrays (may repeat a cell), only cells inside the grid.
    """
    if segments.shape[0] == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    g = (segments.reshape(-1, 2, 2) - origin) / resolution  # (m, 2 ends, 2 xy) in cell units
    start, delta = g[:, 0, :], g[:, 1, :] - g[:, 0, :]
    params = [np.zeros(len(g)), np.ones(len(g))]
    owners = [np.arange(len(g)), np.arange(len(g))]
    for axis in (0, 1):
        lo = np.minimum(g[:, 0, axis], g[:, 1, axis])
        hi = np.maximum(g[:, 0, axis], g[:, 1, axis])
        first = np.floor(lo) + 1.0
        count = np.maximum(np.ceil(hi) - first, 0).astype(np.int64)
        owner = np.repeat(np.arange(len(g)), count)
        offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        line = first[owner] + offset
        params.append((line - start[owner, axis]) / delta[owner, axis])
        owners.append(owner)
    t = np.concatenate(params)
    owner = np.concatenate(owners)
    order = np.lexsort((t, owner))
    t, owner = t[order], owner[order]
    same = owner[1:] == owner[:-1]
    mids = 0.5 * (t[1:] + t[:-1])[same]
    t = np.concatenate([t, mids])
    owner = np.concatenate([owner, owner[1:][same]])
    pts = start[owner] + t[:, None] * delta[owner]
    near = np.rint(pts)
    on_line = np.abs(pts - near) < 1e-9
    low = np.where(on_line, near - 1.0, np.floor(pts)).astype(np.int64)
    high = np.where(on_line, near, np.floor(pts)).astype(np.int64)
    cols = np.concatenate([low[:, 0], high[:, 0], low[:, 0], high[:, 0]])
    rows = np.concatenate([low[:, 1], low[:, 1], high[:, 1], high[:, 1]])
    keep = (rows >= 0) & (rows < shape[0]) & (cols >= 0) & (cols < shape[1])
    return rows[keep], cols[keep]


def polygon_interior_cells(
    segments: FloatArray,
    *,
    polygon: IntArray,
    n_polygons: int,
    origin: FloatArray,
    resolution: float,
    shape: tuple[int, int],
) -> BoolArray:
    """(n_polygons, rows, cols) True where a cell's centre lies inside each closed polygon.

    Scanline even-odd rule: each edge crossing the horizontal line through a row of cell centres
    toggles the parity of every centre to its right.
    """
    rows, cols = shape
    centre_y = origin[1] + (np.arange(rows) + 0.5) * resolution
    closed = (polygon >= 0) & (polygon < n_polygons)
    seg, pid = segments[closed], polygon[closed]
    y0, y1 = seg[:, 1][None, :], seg[:, 3][None, :]
    yc = centre_y[:, None]
    straddle = (y0 > yc) != (y1 > yc)  # (rows, m)
    r_idx, s_idx = np.nonzero(straddle)
    s = seg[s_idx]
    with np.errstate(over="ignore"):  # a nearly horizontal edge: its crossing is far away
        x_cross = s[:, 0] + (centre_y[r_idx] - s[:, 1]) * (s[:, 2] - s[:, 0]) / (s[:, 3] - s[:, 1])
    c0 = np.clip(np.floor((x_cross - origin[0]) / resolution - 0.5) + 1, 0, cols).astype(np.int64)
    flat = (pid[s_idx] * rows + r_idx) * (cols + 1) + c0
    toggles = np.bincount(flat, minlength=n_polygons * rows * (cols + 1))
    parity = np.cumsum(toggles.reshape(n_polygons, rows, cols + 1), axis=2)[:, :, :cols] % 2
    return np.asarray(parity == 1)
