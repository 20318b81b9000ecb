"""Labels of a driven path against hand-computed cells and brute-force references."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sonarcal.core.grid import Grid
from sonarcal.labels.labelling import _liang_barsky, label_path, path_cells, swept_cells

GRID = Grid(cells=16, resolution=0.25)
# micrometre coordinates: at 1e-16 m from a grid line, rounding (not geometry) decides the cell
coord = st.floats(-3.0, 3.0, allow_nan=False).map(lambda v: round(v, 6))
polyline = st.lists(st.tuples(coord, coord), min_size=1, max_size=6).map(np.array)


def _cells(rows: np.ndarray, cols: np.ndarray) -> set[tuple[int, int]]:
    return set(zip(rows.tolist(), cols.tolist(), strict=True))


def test_straight_path_frees_the_cells_it_crosses_and_hit_overrides() -> None:
    labels = label_path(np.array([[0.0, 0.1], [0.95, 0.1]]), np.array([1.1, 0.1]), GRID)
    free = {tuple(c) for c in np.argwhere(labels == 0).tolist()}
    assert free == {(8, 8), (8, 9), (8, 10), (8, 11)}  # x from 0 to 0.95 m, y in row 8
    assert np.argwhere(labels == 1).tolist() == [[8, 12]]
    assert np.count_nonzero(labels == -1) == 256 - 5


def test_hit_overrides_free_and_outside_is_ignored() -> None:
    labels = label_path(np.array([[0.0, 0.1], [1.0, 0.1]]), np.array([0.9, 0.1]), GRID)
    assert labels[8, 11] == 1
    assert labels[8, 10] == 0
    outside = label_path(np.array([[3.0, 3.0], [5.0, 3.0]]), np.array([5.2, 3.0]), GRID)
    assert (outside == -1).all()


def test_diagonal_path_through_a_corner_region_marks_both_neighbours() -> None:
    # from cell (8, 8) to cell (9, 9), crossing y = 0.25 before x = 0.25: through cell (9, 8)
    rows, cols = path_cells(np.array([[0.125, 0.2], [0.375, 0.4]]), GRID)
    assert _cells(rows, cols) == {(8, 8), (9, 8), (9, 9)}


def test_a_single_point_marks_its_cell() -> None:
    rows, cols = path_cells(np.array([[0.3, -0.3]]), GRID)
    assert _cells(rows, cols) == {(6, 9)}


@settings(max_examples=150, deadline=None)
@given(polyline)
def test_path_cells_equal_the_cells_each_segment_really_enters(path: np.ndarray) -> None:
    rows, cols = path_cells(path, GRID)
    exact = _cells(rows, cols)
    # every dense sample's cell is in the result
    if path.shape[0] == 1:
        dense = path
    else:
        t = np.linspace(0, 1, 2001)[:, None]
        dense = np.concatenate([a + t * (b - a) for a, b in itertools.pairwise(path)])
    r, c, inside = GRID.cell_index(dense)
    sampled = _cells(r[inside], c[inside])
    ends = np.vstack([path, path]) if path.shape[0] == 1 else path
    # only a cell the path touches on its lower or left boundary (a corner or an edge it runs
    # along, from outside) may be missed: floor gives it those points alone
    for row, col in sampled - exact:
        lo = np.array([GRID.origin + col * 0.25, GRID.origin + row * 0.25])
        points = dense[inside][(r[inside] == row) & (c[inside] == col)]
        on_boundary = (np.abs(points - lo) < 1e-12).any(axis=1)
        assert on_boundary.all(), (row, col)
    # every result cell is entered by some segment over a positive length, or holds a point of it
    for row, col in exact - sampled:
        lo = np.array([GRID.origin + col * 0.25, GRID.origin + row * 0.25])
        _, _, meets = _liang_barsky(ends[:-1], ends[1:], lo, lo + 0.25)
        assert meets.any(), (row, col)


@settings(max_examples=80, deadline=None)
@given(polyline, st.floats(0.05, 0.6))
def test_swept_cells_are_the_cells_within_radius_of_the_path(
    path: np.ndarray, radius: float
) -> None:
    mask = swept_cells(path, radius, GRID)
    t = np.linspace(0, 1, 801)[:, None]
    dense = (
        path
        if path.shape[0] == 1
        else np.concatenate([a + t * (b - a) for a, b in itertools.pairwise(path)])
    )
    centres = GRID.cell_centres()
    lo = centres - 0.125
    hi = centres + 0.125
    d = np.maximum(np.maximum(lo[:, :, None, :] - dense, 0), dense - hi[:, :, None, :])
    distance = np.hypot(d[..., 0], d[..., 1]).min(axis=-1)
    clear = np.abs(distance - radius) > 0.01  # away from the borderline, where sampling decides
    np.testing.assert_array_equal(mask[clear], (distance < radius)[clear])


def test_body_footprint_frees_more_than_the_centre_line() -> None:
    path = np.array([[0.0, 0.0], [1.5, 0.0]])
    centre = label_path(path, None, GRID)
    body = label_path(path, None, GRID, footprint="body", robot_radius=0.25)
    assert (body[centre == 0] == 0).all()
    assert np.count_nonzero(body == 0) > np.count_nonzero(centre == 0)
    # the disc of 0.25 m covers y in (-0.25, 0.25): rows 7 and 8; rows 6 and 9 only touch it
    assert set(np.argwhere(body == 0)[:, 0].tolist()) == {7, 8}
    assert set(np.argwhere(body == 0)[:, 1].tolist()) == set(range(7, 15))


def _nudge(values: np.ndarray, ulps: np.ndarray) -> np.ndarray:
    """``values`` moved by ``ulps`` (same shape, integers) units in the last place each."""
    out = np.array(values, dtype=np.float64)
    for _ in range(int(np.abs(ulps).max(initial=0))):
        step = ulps != 0
        out[step] = np.nextafter(out[step], np.where(ulps[step] > 0, np.inf, -np.inf))
        ulps = ulps - np.sign(ulps)
    return out


# poses on half cells and headings on multiples of 45°: the path's points land exactly on cell
# boundaries, where a last-bit difference of a sine (another CPU's SIMD path) used to flip a label
half_cell = st.integers(-8, 8).map(lambda k: k * 0.125)
heading = st.integers(-4, 4).map(lambda k: k * np.pi / 4)
aligned_pose = st.tuples(half_cell, half_cell, heading)
mount = st.sampled_from([(0.0, 0.0, 0.0), (0.25, 0.0, 0.0), (0.125, 0.125, np.pi / 4)])


@settings(max_examples=200, deadline=None)
@given(
    st.lists(aligned_pose, min_size=2, max_size=6),
    mount,
    st.sampled_from(["center", "body"]),
    st.floats(0.1, 3.0),
    st.data(),
)
def test_labels_do_not_change_when_every_pose_and_range_moves_a_few_ulps(
    poses: list[tuple[float, float, float]],
    sensor_mount: tuple[float, float, float],
    footprint: str,
    range_m: float,
    data: st.DataObject,
) -> None:
    from sonarcal.core.records import Contacts, Odometry, Readings
    from sonarcal.labels.segmentation import SampleBuilder

    odom = np.array(poses, dtype=np.float64)
    times = np.arange(len(poses), dtype=np.int64) * 10**8
    ulps = st.integers(-4, 4)

    def labels(pose: np.ndarray, mount_pose: np.ndarray, s: float) -> np.ndarray:
        builder = SampleBuilder(GRID, mount_pose[None, :], footprint=footprint)  # type: ignore[arg-type]
        out = builder.feed(
            Readings(np.array([0], np.int64), np.array([s]), np.array([0], np.int64)),
            Odometry(times, pose),
            Contacts(times[-1:], np.array([[0.25, 0.0]]), np.array([np.nan])),
            final=True,
        )
        return out.labels

    exact = labels(odom, np.array(sensor_mount), range_m)
    nudged_pose = _nudge(
        odom,
        np.array(data.draw(st.lists(ulps, min_size=odom.size, max_size=odom.size))).reshape(
            odom.shape
        ),
    )
    nudged_mount = _nudge(
        np.array(sensor_mount), np.array(data.draw(st.lists(ulps, min_size=3, max_size=3)))
    )
    nudged_range = float(_nudge(np.array([range_m]), np.array([data.draw(ulps)]))[0])
    assert exact.shape == (1, 16, 16)
    np.testing.assert_array_equal(labels(nudged_pose, nudged_mount, nudged_range), exact)
