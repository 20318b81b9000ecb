"""Log-odds fusion and ego-motion resampling against hand-computed and exact references."""

from __future__ import annotations

import numpy as np
import pytest

from sonarcal.fusion import LOGODDS_LIMIT, LocalMap, OdomMap, logodds, occupancy_values, probability
from sonarcal.grid import Grid

SENSOR = Grid(4, 0.25)


def _sensor_grid() -> np.ndarray:
    p = np.full((4, 4), 0.5)
    p[1, 3] = 0.9  # row 1 (y in [-0.25, 0)), col 3 (x in [0.25, 0.5))
    p[2, 2] = 0.2
    return p


def test_two_readings_add_their_log_odds_where_the_grid_covers() -> None:
    local = LocalMap(Grid(8, 0.25))
    lo = logodds(_sensor_grid())
    local.fuse(lo, SENSOR, np.zeros(3))
    local.fuse(lo, SENSOR, np.zeros(3))
    # sensor cell (r, c) covers local cell (r + 2, c + 2): same resolution, centred
    assert local.logodds[3, 5] == pytest.approx(2 * np.log(0.9 / 0.1))
    assert local.logodds[4, 4] == pytest.approx(2 * np.log(0.2 / 0.8))
    assert local.probabilities()[3, 5] == pytest.approx(0.81 / (0.81 + 0.01))
    assert local.known_mask.sum() == 16
    assert not local.known_mask[0, 0]


def test_a_mounted_sensor_shifts_its_cells_and_the_sum_is_clamped() -> None:
    local = LocalMap(Grid(8, 0.25))
    certain = np.full((4, 4), 0.99)
    for _ in range(10):
        local.fuse(logodds(certain), SENSOR, np.array([0.25, 0.0, 0.0]))
    assert local.known_mask[2:6, 3:7].all()
    assert not local.known_mask[:, 2].any()
    assert local.logodds[2:6, 3:7] == pytest.approx(np.full((4, 4), LOGODDS_LIMIT))


def test_translation_by_whole_cells_is_exact_and_new_cells_are_unknown() -> None:
    local = LocalMap(Grid(8, 0.25))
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
def test_rotation_by_quarter_turns_is_exact(turns: int) -> None:
    grid = Grid(8, 0.25)
    local = LocalMap(grid)
    before = np.random.default_rng(2).normal(size=(8, 8))
    local.logodds = before.copy()
    local.known = np.ones((8, 8))
    local.move(np.array([0.0, 0.0, turns * np.pi / 2]))
    # reference: each new cell centre, rotated into the old frame, is an old cell centre
    centres = grid.cell_centres()
    angle = turns * np.pi / 2
    old_x = np.cos(angle) * centres[..., 0] - np.sin(angle) * centres[..., 1]
    old_y = np.sin(angle) * centres[..., 0] + np.cos(angle) * centres[..., 1]
    row, col, inside = grid.cell_index(np.stack([old_x, old_y], axis=-1))
    assert inside.all()
    np.testing.assert_allclose(local.logodds, before[row, col], atol=1e-12)


def test_bilinear_resampling_of_a_half_cell_shift_averages_neighbours() -> None:
    local = LocalMap(Grid(8, 0.25))
    local.logodds = np.tile(np.arange(8.0), (8, 1))  # log-odds equal to the column index
    local.known = np.ones((8, 8))
    local.move(np.array([0.125, 0.0, 0.0]))
    np.testing.assert_allclose(local.logodds[:, :7], np.tile(np.arange(7.0) + 0.5, (8, 1)))
    np.testing.assert_allclose(local.logodds[:, 7], 7.0 * 0.5)  # half from outside (unknown, 0)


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


def test_occupancy_values_follow_nav_msgs() -> None:
    values = occupancy_values(
        np.array([0.0, 10.0, -10.0, 1.0]), np.array([True, True, True, False])
    )
    assert values.tolist() == [50, 100, 0, -1]
    assert probability(logodds(np.array([0.3])))[0] == pytest.approx(0.3)
