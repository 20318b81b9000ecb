"""Geometry primitives against brute-force references (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from matplotlib.path import Path

from sonarcal.sim import geometry

coord = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
segment = st.tuples(coord, coord, coord, coord).filter(
    lambda s: math.hypot(s[2] - s[0], s[3] - s[1]) > 1e-3
)
segments = st.lists(segment, min_size=1, max_size=6).map(lambda s: np.array(s, dtype=float))
angle = st.floats(-math.pi, math.pi, allow_nan=False)


def _dist_point_segment(p: np.ndarray, s: np.ndarray) -> float:
    """Reference distance from a point to one segment by a 1-D minimisation in closed form."""
    a, b = s[:2], s[2:]
    e = b - a
    t = min(max(float(np.dot(p - a, e) / np.dot(e, e)), 0.0), 1.0)
    return float(np.linalg.norm(p - (a + t * e)))


def _min_dist(p: np.ndarray, segs: np.ndarray) -> float:
    return min(_dist_point_segment(p, s) for s in segs)


def _min_dist_many(points: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """(p,) reference distance from many points to the nearest segment (clamped projection)."""
    a, e = segs[None, :, :2], (segs[:, 2:] - segs[:, :2])[None]
    rel = points[:, None, :] - a
    t = np.clip((rel * e).sum(-1) / (e * e).sum(-1), 0.0, 1.0)
    return np.asarray(np.linalg.norm(rel - t[..., None] * e, axis=-1).min(axis=1))


@given(segments, coord, coord, angle)
def test_ray_hits_match_a_parametric_solve(
    segs: np.ndarray, ox: float, oy: float, a: float
) -> None:
    d = np.array([math.cos(a), math.sin(a)])
    t = geometry.ray_segment_hits(np.array([[ox, oy]]), d[None, :], segs)[0]
    for j, s in enumerate(segs):
        e = s[2:] - s[:2]
        m = np.array([d, -e]).T
        if abs(np.linalg.det(m)) < 1e-9:
            continue  # (nearly) parallel: no unique solve
        tt, u = np.linalg.solve(m, s[:2] - np.array([ox, oy]))
        if 1e-6 < u < 1 - 1e-6 and tt > 1e-6:
            assert t[j] == np.float64(t[j])
            assert abs(t[j] - tt) < 1e-6 * max(1.0, tt)
        elif (u < -1e-6 or u > 1 + 1e-6) or tt < -1e-6:
            assert t[j] == np.inf


@given(segments, coord, coord, angle)
def test_first_hit_is_the_nearest(segs: np.ndarray, ox: float, oy: float, a: float) -> None:
    d = np.array([[math.cos(a), math.sin(a)]])
    o = np.array([[ox, oy]])
    t, j = geometry.first_hits(o, d, segs)
    every = geometry.ray_segment_hits(o, d, segs)[0]
    assert t[0] == every.min()
    assert (j[0] == -1) == (t[0] == np.inf)
    if j[0] >= 0:
        point = o[0] + t[0] * d[0]
        assert _dist_point_segment(point, segs[j[0]]) < 1e-9 * max(1.0, t[0])


@settings(max_examples=150, deadline=None)
@given(segments, st.tuples(coord, coord), angle, st.floats(0.0, 5.0), st.floats(0.05, 0.6))
def test_swept_disc_against_dense_sampling(
    segs: np.ndarray, xy: tuple[float, float], a: float, length: float, radius: float
) -> None:
    start = np.array(xy)
    assume(_min_dist(start, segs) > radius + 1e-6)
    d = np.array([math.cos(a), math.sin(a)])
    dist, contact = geometry.swept_disc_contact(
        start[None], d[None], np.array([length]), radius, segs
    )
    s_star = dist[0]
    samples = np.linspace(0.0, length, 2001)
    clearance = _min_dist_many(start + samples[:, None] * d, segs)
    if np.isinf(s_star):
        assert clearance.min() >= radius - 1e-9
        assert np.isnan(contact[0]).all()
        return
    assert 0.0 <= s_star <= length
    centre = start + s_star * d
    # touching exactly at s*: the contact lies on a segment and on the disc's perimeter
    assert abs(_min_dist(centre, segs) - radius) < 1e-8
    assert _min_dist(contact[0], segs) < 1e-8
    assert abs(np.linalg.norm(contact[0] - centre) - radius) < 1e-8
    # and nowhere before s* does the disc overlap a segment
    before = samples < s_star - 1e-9
    assert (clearance[before] >= radius - 1e-9).all()


@given(segments, st.tuples(coord, coord), st.floats(0.0, 1.0), st.floats(0.05, 0.4))
def test_touching_disc_moving_away_is_free_moving_in_hits_at_zero(
    segs: np.ndarray, xy: tuple[float, float], along: float, radius: float
) -> None:
    # aim at a point of the first segment (so it must touch), drive to the contact, then try to
    # move back the way it came and further in
    start = np.array(xy)
    assume(_min_dist(start, segs) > radius + 1e-6)
    target = segs[0, :2] + along * (segs[0, 2:] - segs[0, :2])
    d = (target - start)[None] / np.linalg.norm(target - start)
    dist, _ = geometry.swept_disc_contact(start[None], d, np.array([10.0]), radius, segs)
    assert dist[0] <= np.linalg.norm(target - start)
    at = start + dist[0] * d[0]
    s_back, _ = geometry.swept_disc_contact(at[None], -d, np.array([dist[0]]), radius, segs)
    assert np.isinf(s_back[0]) or s_back[0] >= dist[0] - 1e-7
    s_in, _ = geometry.swept_disc_contact(at[None], d, np.array([1.0]), radius, segs)
    assert s_in[0] < 1e-6


def test_swept_disc_known_cases() -> None:
    wall = np.array([[2.0, -1.0, 2.0, 1.0]])
    dist, contact = geometry.swept_disc_contact(
        np.array([[0.0, 0.0], [0.0, 1.2], [0.0, 3.0]]),
        np.array([[1.0, 0.0]] * 3),
        np.array([5.0, 5.0, 5.0]),
        0.25,
        wall,
    )
    assert dist[0] == 1.75
    np.testing.assert_allclose(contact[0], [2.0, 0.0])
    # passes 0.2 m above the end point (2, 1): touches the end point itself
    assert abs(dist[1] - (2.0 - math.sqrt(0.25**2 - 0.2**2))) < 1e-12
    np.testing.assert_allclose(contact[1], [2.0, 1.0])
    assert np.isinf(dist[2])


@given(st.lists(st.tuples(coord, coord), min_size=1, max_size=20), segments)
def test_point_segment_distance(points: list[tuple[float, float]], segs: np.ndarray) -> None:
    pts = np.array(points)
    got = geometry.point_segment_distance(pts, segs)
    want = np.array([[_dist_point_segment(p, s) for s in segs] for p in pts])
    np.testing.assert_allclose(got, want, atol=1e-9)


def _star_polygon(centre: tuple[float, float], radii: list[float]) -> np.ndarray:
    phi = np.linspace(0.0, 2.0 * math.pi, len(radii), endpoint=False)
    r = np.array(radii)
    return np.stack([centre[0] + r * np.cos(phi), centre[1] + r * np.sin(phi)], axis=1)


def _edges(v: np.ndarray) -> np.ndarray:
    return np.concatenate([v, np.roll(v, -1, axis=0)], axis=1)


star = st.builds(
    _star_polygon,
    st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    st.lists(st.floats(0.2, 2.0), min_size=3, max_size=9),
)


@given(st.lists(star, min_size=1, max_size=3), st.integers(0, 2**31))
def test_inside_polygons_matches_matplotlib(polys: list[np.ndarray], seed: int) -> None:
    segs = np.concatenate([_edges(p) for p in polys])
    ids = np.concatenate([np.full(len(p), i) for i, p in enumerate(polys)])
    pts = np.random.default_rng(seed).uniform(-3, 3, size=(200, 2))
    got = geometry.inside_polygons(pts, segs, ids, len(polys))
    for i, p in enumerate(polys):
        want = Path(p).contains_points(pts)
        far = geometry.point_segment_distance(pts, _edges(p)).min(axis=1) > 1e-9
        np.testing.assert_array_equal(got[far, i], want[far])


def _touches_boxes(seg: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Liang–Barsky, vectorised over boxes: does the closed segment meet each closed box?

    Args:
        seg: (4,); lo, hi: (k, 2) box corners. Returns (k,) bool.
    """
    p0, d = seg[:2], seg[2:] - seg[:2]
    t0 = np.zeros(len(lo))
    t1 = np.ones(len(lo))
    ok = np.ones(len(lo), dtype=bool)
    for k in range(2):
        for p, q in ((-d[k], p0[k] - lo[:, k]), (d[k], hi[:, k] - p0[k])):
            if p == 0:
                ok &= q >= 0
            elif p < 0:
                with np.errstate(over="ignore"):  # a nearly degenerate segment: ±inf is right
                    t0 = np.maximum(t0, q / p)
            else:
                with np.errstate(over="ignore"):
                    t1 = np.minimum(t1, q / p)
    return np.asarray(ok & (t0 <= t1))


grid_coord = st.one_of(
    st.floats(-2.0, 2.0, allow_nan=False), st.integers(-8, 8).map(lambda i: i * 0.25)
)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(grid_coord, grid_coord, grid_coord, grid_coord), min_size=1, max_size=4))
def test_supercover_is_exactly_the_touched_cells(raw: list[tuple[float, ...]]) -> None:
    segs = np.array(raw, dtype=float)
    res, origin, shape = 0.25, np.array([-2.5, -2.5]), (20, 20)
    rows, cols = geometry.supercover_cells(segs, origin, res, shape)
    got = np.zeros(shape, dtype=bool)
    got[rows, cols] = True
    tol = 1e-7
    rr, cc = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    lo = origin + np.stack([cc.ravel(), rr.ravel()], axis=1) * res
    hi = lo + res
    wide = np.any([_touches_boxes(s, lo - tol, hi + tol) for s in segs], axis=0).reshape(shape)
    narrow = np.any([_touches_boxes(s, lo + tol, hi - tol) for s in segs], axis=0).reshape(shape)
    assert not (narrow & ~got).any(), "a crossed cell is not covered"
    assert not (got & ~wide).any(), "a covered cell is not touched"


def test_supercover_of_a_wall_on_a_grid_line_covers_both_sides() -> None:
    rows, cols = geometry.supercover_cells(
        np.array([[0.0, 0.0, 1.0, 0.0]]), np.array([-1.0, -1.0]), 0.5, (4, 4)
    )
    assert sorted(set(zip(rows.tolist(), cols.tolist(), strict=True))) == [
        (1, 1), (1, 2), (1, 3), (2, 1), (2, 2), (2, 3)
    ]  # fmt: skip


@given(st.lists(star, min_size=1, max_size=3))
def test_polygon_interior_cells_match_centres_inside(polys: list[np.ndarray]) -> None:
    segs = np.concatenate([_edges(p) for p in polys])
    ids = np.concatenate([np.full(len(p), i) for i, p in enumerate(polys)])
    res, origin, shape = 0.1, np.array([-3.0, -3.05]), (61, 59)
    got = geometry.polygon_interior_cells(
        segs, polygon=ids, n_polygons=len(polys), origin=origin, resolution=res, shape=shape
    )
    cc = origin + (np.stack(np.meshgrid(np.arange(shape[1]), np.arange(shape[0])), -1) + 0.5) * res
    centres = cc.reshape(-1, 2)
    for i, p in enumerate(polys):
        want = Path(p).contains_points(centres)
        far = geometry.point_segment_distance(centres, _edges(p)).min(axis=1) > 1e-9
        np.testing.assert_array_equal(got[i].reshape(-1)[far], want[far])
