"""Log-odds fusion, the local map's and the keyframe map's motion, against exact references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sonarcal.core import se2
from sonarcal.core.grid import Grid
from sonarcal.maps.fusion import (
    LOGODDS_LIMIT,
    Footprints,
    OdomMap,
    logodds,
    percent_in_range,
    probability,
)
from sonarcal.maps.keyframemap import KeyframeMap
from sonarcal.maps.localmap import LocalMap
from sonarcal.maps.novelty import ReadingNovelty

SENSOR = Grid(4, 0.25)


def _sensor_grid() -> np.ndarray:
    p = np.full((4, 4), 0.5)
    p[1, 3] = 0.9  # row 1 (y in [-0.25, 0)), col 3 (x in [0.25, 0.5))
    p[2, 2] = 0.2
    return p


def _fuse(local: LocalMap, lo: np.ndarray, body: np.ndarray, mount: np.ndarray) -> np.ndarray:
    """One reading (c, c) from a sensor at ``mount`` on a body at ``body``; the read-out."""
    sensor_pose = se2.compose(body, mount)[None]
    footprints = Footprints.of(sensor_pose, SENSOR, 0.25)
    return local.fuse(lo[None], footprints, np.asarray(body, dtype=float)[None])[0]


def test_two_readings_add_their_log_odds_where_the_grid_covers() -> None:
    local = LocalMap(Grid(8, 0.25))
    lo = logodds(_sensor_grid())
    _fuse(local, lo, np.zeros(3), np.zeros(3))
    values = _fuse(local, lo, np.zeros(3), np.zeros(3))
    # sensor cell (r, c) covers local cell (r + 2, c + 2): same resolution, centred
    assert local.logodds[3, 5] == pytest.approx(2 * np.log(0.9 / 0.1), rel=1e-6)
    assert local.logodds[4, 4] == pytest.approx(2 * np.log(0.2 / 0.8), rel=1e-6)
    assert local.probabilities()[3, 5] == pytest.approx(0.81 / (0.81 + 0.01), rel=1e-6)
    assert values[3, 5] == round(100 * 0.81 / 0.82)
    assert local.known.sum() == 16
    assert not local.known[0, 0]
    assert values[0, 0] == -1


def test_a_mounted_sensor_shifts_its_cells_and_the_sum_is_clamped() -> None:
    local = LocalMap(Grid(8, 0.25))
    certain = np.full((4, 4), 0.99)
    for _ in range(10):
        _fuse(local, logodds(certain), np.zeros(3), np.array([0.25, 0.0, 0.0]))
    assert local.known[2:6, 3:7].all()
    assert not local.known[:, 2].any()
    assert local.logodds[2:6, 3:7] == pytest.approx(np.full((4, 4), LOGODDS_LIMIT))


def _random_map(local: LocalMap, rng: np.random.Generator) -> None:
    """Every cell of an 8 × 8 map known, with random log-odds (sixteen 4 × 4 readings)."""
    for x in (-0.5, 0.5):
        for y in (-0.5, 0.5):
            _fuse(local, rng.normal(size=(4, 4)), np.zeros(3), np.array([x, y, 0.0]))


def test_translation_by_whole_cells_is_exact_and_new_cells_are_unknown() -> None:
    local = LocalMap(Grid(8, 0.25))
    _random_map(local, np.random.default_rng(1))
    before = local.logodds.copy()
    assert local.known.all()
    local.move_to(np.array([0.5, -0.25, 0.0]))  # forward two cells, right one cell
    # new cell (r, c) is old cell (r - 1, c + 2)
    np.testing.assert_array_equal(local.logodds[1:, :6], before[:-1, 2:])
    assert (local.values()[:, 6:] == -1).all()
    assert (local.values()[0, :] == -1).all()
    assert local.known[1:, :6].all()


def _turned(grid: Grid, before: np.ndarray, turns: int) -> np.ndarray:
    """Reference: a map (cells, cells) seen after turning by quarter turns; each new cell centre,
    rotated into the old frame, is an old cell centre."""
    centres = grid.cell_centres()
    angle = turns * np.pi / 2
    old_x = np.cos(angle) * centres[..., 0] - np.sin(angle) * centres[..., 1]
    old_y = np.sin(angle) * centres[..., 0] + np.cos(angle) * centres[..., 1]
    row, col, inside = grid.cell_index(np.stack([old_x, old_y], axis=-1))
    assert inside.all()
    return before[row, col]


@pytest.mark.parametrize("turns", [1, 2, 3])
def test_rotation_by_quarter_turns_is_exact(turns: int) -> None:
    grid = Grid(8, 0.25)
    local = LocalMap(grid)
    _random_map(local, np.random.default_rng(2))
    before = local.logodds.copy()
    local.move_to(np.array([0.0, 0.0, turns * np.pi / 2]))
    np.testing.assert_array_equal(local.logodds, _turned(grid, before, turns))


def test_turning_in_place_forgets_nothing_and_cells_that_leave_come_back_unknown() -> None:
    local = LocalMap(Grid(8, 0.25))
    _random_map(local, np.random.default_rng(3))
    before = local.logodds.copy()
    for yaw in np.linspace(0.0, 2 * np.pi, 73):  # a full turn in 5° steps, corners included
        local.move_to(np.array([0.0, 0.0, yaw]))
    np.testing.assert_array_equal(local.logodds, before)
    for x in np.arange(0.0, 4.0, 0.05):  # away in small steps, out of the window, and back
        local.move_to(np.array([x, 0.0, 0.0]))
    for x in np.arange(4.0, -0.01, -0.05):
        local.move_to(np.array([x, 0.0, 0.0]))
    assert not local.known.any()
    for jump in (15.0, 50.0):  # the buffer (11.5 m) moves by one to two sides, and by more
        _random_map(local, np.random.default_rng(3))
        local.move_to(np.array([jump, 0.0, 0.0]))
        assert not local.known.any()
        local.move_to(np.array([0.0, 0.0, 0.0]))
        assert not local.known.any()


def test_odom_map_places_a_reading_at_its_pose_and_grows_to_negative_coordinates() -> None:
    odom = OdomMap(resolution=0.25)
    lo = logodds(_sensor_grid())
    odom.fuse(lo, SENSOR, np.array([-20.0, 3.0, 0.0]))
    cell = np.floor((np.array([-20.0 + 0.375, 3.0 - 0.125]) - odom.origin) / 0.25).astype(int)
    assert odom.logodds[cell[1], cell[0]] == pytest.approx(np.log(9.0))
    assert odom.known.sum() == 16
    # the same reading turned by 90°: the 0.9 cell now lies left of the sensor
    odom.fuse(lo, SENSOR, np.array([-20.0, 3.0, np.pi / 2]))
    cell = np.floor((np.array([-20.0 + 0.125, 3.0 + 0.375]) - odom.origin) / 0.25).astype(int)
    assert odom.logodds[cell[1], cell[0]] == pytest.approx(np.log(9.0))
    assert odom.logodds.shape[0] % 64 == 0


def test_odom_map_growth_is_bounded() -> None:
    odom = OdomMap(resolution=0.25, max_cells=128)
    lo = logodds(_sensor_grid())
    for x in np.arange(0.0, 100.0, 1.0):
        odom.fuse(lo, SENSOR, np.array([x, 0.0, 0.0]))
    assert max(odom.logodds.shape) <= 128
    assert odom.cells_not_mapped > 0


def test_percent_values_follow_nav_msgs_within_the_clamp() -> None:
    lo = np.linspace(-LOGODDS_LIMIT, LOGODDS_LIMIT, 100_001)
    exact = probability(lo) * 100.0  # the table's step moves a value by < 0.014 points
    assert np.abs(percent_in_range(lo) - exact).max() <= 0.5 + 0.014
    assert np.mean(percent_in_range(lo) == np.rint(exact)) > 0.998
    assert percent_in_range(np.array([0.0, LOGODDS_LIMIT, -LOGODDS_LIMIT])).tolist() == [50, 99, 1]
    lo32 = lo.astype(np.float32)  # float32 rounds the bound up: still the first and last entries
    assert percent_in_range(lo32, clamped=True)[[0, -1]].tolist() == [1, 99]
    assert probability(logodds(np.array([0.3])))[0] == pytest.approx(0.3)


def test_the_odom_map_keeps_its_occupancy_grid_values() -> None:
    odom = OdomMap(resolution=0.25)
    lo = logodds(_sensor_grid())
    odom.fuse(lo, SENSOR, np.array([0.3, -0.2, 0.4]))
    odom.fuse(lo, SENSOR, np.array([0.5, -0.2, 0.0]))
    assert odom.known.sum() > 16  # two footprints, overlapping
    np.testing.assert_array_equal(odom.values >= 0, odom.known)
    exact = probability(odom.logodds[odom.known]) * 100.0
    assert np.abs(odom.values[odom.known] - exact).max() <= 0.5 + 0.014


def test_keyframe_map_two_readings_add_their_log_odds_where_the_grid_covers() -> None:
    local = KeyframeMap(Grid(8, 0.25))
    lo = logodds(_sensor_grid())
    local.fuse(lo, SENSOR, np.zeros(3))
    local.fuse(lo, SENSOR, np.zeros(3))
    # sensor cell (r, c) covers local cell (r + 2, c + 2): same resolution, centred
    assert local.logodds[3, 5] == pytest.approx(2 * np.log(0.9 / 0.1))
    assert local.logodds[4, 4] == pytest.approx(2 * np.log(0.2 / 0.8))
    assert local.probabilities()[3, 5] == pytest.approx(0.81 / (0.81 + 0.01))
    assert local.known_mask.sum() == 16
    assert not local.known_mask[0, 0]


def test_keyframe_map_a_mounted_sensor_shifts_its_cells_and_the_sum_is_clamped() -> None:
    local = KeyframeMap(Grid(8, 0.25))
    certain = np.full((4, 4), 0.99)
    for _ in range(10):
        local.fuse(logodds(certain), SENSOR, np.array([0.25, 0.0, 0.0]))
    assert local.known_mask[2:6, 3:7].all()
    assert not local.known_mask[:, 2].any()
    assert local.logodds[2:6, 3:7] == pytest.approx(np.full((4, 4), LOGODDS_LIMIT))


def test_keyframe_map_translation_by_whole_cells_is_exact_and_new_cells_are_unknown() -> None:
    local = KeyframeMap(Grid(8, 0.25))
    rng = np.random.default_rng(1)
    before = rng.normal(size=(8, 8))
    local.logodds = before.copy()
    local.known = np.ones((8, 8))
    local.move(np.array([0.5, -0.25, 0.0]))  # forward two cells, right one cell
    # new cell (r, c) is old cell (r - 1, c + 2)
    np.testing.assert_allclose(local.logodds[1:, :6], before[:-1, 2:], atol=1e-12)
    assert (local.logodds[:, 6:] == 0).all()
    assert (local.logodds[0, :] == 0).all()
    assert not local.known_mask[:, 6:].any()
    assert local.known_mask[1:, :6].all()


@pytest.mark.parametrize("turns", [1, 2, 3])
def test_keyframe_map_rotation_by_quarter_turns_is_exact(turns: int) -> None:
    grid = Grid(8, 0.25)
    local = KeyframeMap(grid)
    before = np.random.default_rng(2).normal(size=(8, 8))
    local.logodds = before.copy()
    local.known = np.ones((8, 8))
    local.move(np.array([0.0, 0.0, turns * np.pi / 2]))
    np.testing.assert_allclose(local.logodds, _turned(grid, before, turns), atol=1e-12)


def test_keyframe_map_bilinear_resampling_of_a_half_cell_shift_averages_neighbours() -> None:
    local = KeyframeMap(Grid(8, 0.25))
    local.logodds = np.tile(np.arange(8.0), (8, 1))  # log-odds equal to the column index
    local.known = np.ones((8, 8))
    local.move(np.array([0.125, 0.0, 0.0]))
    np.testing.assert_allclose(local.logodds[:, :7], np.tile(np.arange(7.0) + 0.5, (8, 1)))
    np.testing.assert_allclose(local.logodds[:, 7], 7.0 * 0.5)  # half from outside (unknown, 0)


def test_novelty_weighs_a_stationary_sensor_harmonically_and_a_moving_one_fully() -> None:
    novelty = ReadingNovelty(distance=0.25, angle=math.radians(15.0), window=100)
    still = np.zeros((4, 3))
    np.testing.assert_allclose(novelty.weights(still), [1.0, 1 / 2, 1 / 3, 1 / 4])
    np.testing.assert_allclose(novelty.weights(still[:2]), [1 / 5, 1 / 6])  # streams on
    moving = np.column_stack([1.0 + 0.3 * np.arange(1, 5), np.zeros(4), np.zeros(4)])
    np.testing.assert_allclose(novelty.weights(moving), 1.0)  # a cell apart every time
    turned = np.array([[1.3, 0.0, math.radians(20.0)]])  # the first move's place, another view
    np.testing.assert_allclose(novelty.weights(turned), 1.0)
    short = ReadingNovelty(distance=0.25, angle=math.radians(15.0), window=2)
    np.testing.assert_allclose(short.weights(np.zeros((5, 3))), [1, 1 / 2, 1 / 3, 1 / 3, 1 / 3])
    with pytest.raises(ValueError, match="window"):
        ReadingNovelty(0.25, 0.1, 0)
