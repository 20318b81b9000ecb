"""A model with a known grid placed at known poses: the fused maps hold the hand-computed values."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sonarcal.core import se2
from sonarcal.core.grid import Grid
from sonarcal.maps.convert import ConvertOptions, convert_logs
from sonarcal.maps.fusion import LOGODDS_LIMIT, Footprints, OdomMap, logodds
from sonarcal.maps.localmap import LocalMap
from sonarcal.maps.mapfusion import MapFusion
from tests.convert_support import T0, grid_value, known_grid_model, read_messages, write_log

# 4 × 4 cells of 0.25 m: row 1 = y in [-0.25, 0), col 3 = x in [0.25, 0.5) of the sensor
GRID = np.full((4, 4), 0.5)
GRID[1, 3] = 0.9  # A, centre (0.375, -0.125) in the sensor frame
GRID[2, 2] = 0.2  # B, centre (0.125, 0.125)
GRID[1, 0] = 0.7  # C, centre (-0.375, -0.125)
ODOMETRY = [
    (0.0, 0.0, 0.0, 0.0),
    (2.0, 1.0, 0.0, 0.0),
    (3.0, 1.0, 0.0, 0.0),
    (4.0, 1.0, 0.0, math.pi / 2),
]


def _pct(*probabilities: float) -> int:
    lo = sum(math.log(p / (1 - p)) for p in probabilities)
    return round(100.0 / (1.0 + math.exp(-lo)))


@pytest.fixture(scope="module")
def converted(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[tuple[int, Any]]]:
    folder = tmp_path_factory.mktemp("known")
    model, reading = known_grid_model(GRID)
    # readings at 1 s (odometry interpolated half-way: body at x = 0.5), 2 s and 4 s (90° left)
    log = write_log(
        folder / "in.mcap",
        odometry=ODOMETRY,
        readings=[(1.0, reading), (2.0, reading), (4.0, reading)],
    )
    out = folder / "grids.mcap"
    options = ConvertOptions(map_cells=16, reading_prior="0.5")
    result = convert_logs([log], model, out, options, force=False)
    assert result.summary.converted == 3
    assert result.warnings == []
    return read_messages(out)


def test_the_odom_map_holds_the_hand_computed_sums(
    converted: dict[str, list[tuple[int, Any]]],
) -> None:
    final = converted["/sonarcal/map"][-1][1]
    assert final.header.frame_id == "odom"
    # sensor poses: (0.75, 0, 0), (1.25, 0, 0), (1.0, 0.25, 90°) (mount 0.25 m ahead of the body)
    assert grid_value(final, 1.125, -0.125) == _pct(0.9, 0.7)  # A of reading 1 + C of reading 2
    assert grid_value(final, 0.875, 0.125) == _pct(0.2)  # B of reading 1
    assert grid_value(final, 1.625, -0.125) == _pct(0.9)  # A of reading 2
    assert grid_value(final, 1.375, 0.125) == _pct(0.2)  # B of reading 2
    assert grid_value(final, 1.125, 0.625) == _pct(0.9)  # A of reading 3, turned left
    assert grid_value(final, 0.875, 0.375) == _pct(0.2)  # B of reading 3
    assert grid_value(final, 1.125, -0.375) == 50  # covered, no evidence
    assert grid_value(final, 0.125, 0.125) == -1  # never covered
    assert _pct(0.9, 0.7) == 95


def test_the_local_map_follows_the_robot(converted: dict[str, list[tuple[int, Any]]]) -> None:
    maps = converted["/sonarcal/local_map"]
    assert [t - T0 for t, _ in maps] == [10**9, 2 * 10**9, 4 * 10**9]
    last = maps[-1][1]
    assert last.header.frame_id == "base_link"
    assert (last.info.width, last.info.height, last.info.resolution) == (16, 16, 0.25)
    assert (last.info.origin.position.x, last.info.origin.position.y) == (-2.0, -2.0)
    body = np.array([1.0, 0.0, math.pi / 2])
    for odom_xy, value in (
        ((1.125, -0.125), _pct(0.9, 0.7)),
        ((1.625, -0.125), _pct(0.9)),
        ((1.125, 0.625), _pct(0.9)),
        ((1.125, -0.375), 50),
    ):
        x, y = se2.transform_points(se2.invert(body), np.array(odom_xy))
        assert grid_value(last, float(x), float(y)) == value  # whole cells, quarter turns: exact
    # after the first reading only its own grid is known
    first = maps[0][1]
    assert int((np.asarray(first.data) >= 0).sum()) == 16
    assert grid_value(first, 0.25 + 0.375, -0.125) == 90


def test_each_sensor_grid_is_the_network_output_centred_on_the_sensor(
    converted: dict[str, list[tuple[int, Any]]],
) -> None:
    grids = converted["/sonarcal/sensor_grid"]
    assert len(grids) == 3
    for _, msg in grids:
        assert msg.header.frame_id == "sonar"
        assert (msg.info.origin.position.x, msg.info.origin.position.y) == (-0.5, -0.5)
        np.testing.assert_array_equal(
            np.asarray(msg.data).reshape(4, 4), np.rint(GRID * 100).astype(np.int8)
        )


def test_tf_and_the_copied_mount(converted: dict[str, list[tuple[int, Any]]]) -> None:
    tf = {t - T0: m.transforms[0] for t, m in converted["/tf"]}
    at_reading = tf[10**9]  # the interpolated pose of the first reading
    assert (at_reading.header.frame_id, at_reading.child_frame_id) == ("odom", "base_link")
    assert at_reading.transform.translation.x == pytest.approx(0.5)
    turned = tf[4 * 10**9].transform.rotation
    assert 2 * math.atan2(turned.z, turned.w) == pytest.approx(math.pi / 2)
    (static,) = converted["/tf_static"]
    assert static[1].transforms[0].child_frame_id == "sonar"


def _brute_force_odom(
    evidence: np.ndarray,
    grid: Grid,
    poses: np.ndarray,
    cells: np.ndarray,
    res: float,
    origin: np.ndarray,
) -> np.ndarray:
    """Reference: each map cell centre located in each reading's grid one by one, clamped sums."""
    out = np.zeros(len(cells))
    for k, (row, col) in enumerate(cells):
        centre = origin + (np.array([col, row]) + 0.5) * res
        total = 0.0
        for lo, pose in zip(evidence, poses, strict=True):
            x, y = se2.transform_points(se2.invert(pose), centre)
            c = math.floor((x + grid.half_extent) / grid.resolution)
            r = math.floor((y + grid.half_extent) / grid.resolution)
            if 0 <= c < grid.cells and 0 <= r < grid.cells:
                total = min(max(total + lo[r, c], -LOGODDS_LIMIT), LOGODDS_LIMIT)
        out[k] = total
    return out


def test_batched_odom_fusion_equals_a_brute_force_reference() -> None:
    rng = np.random.default_rng(3)
    grid = Grid(6, 0.25)
    k = 40
    evidence = logodds(rng.random((k, 6, 6))) * 2.0  # strong: many sums reach the clamp
    poses = np.column_stack(
        [rng.normal(0, 0.3, k), rng.normal(0, 0.3, k), rng.uniform(-np.pi, np.pi, k)]
    )
    odom = OdomMap(0.25)
    odom.fuse_many(evidence, grid, poses)
    cells = np.argwhere(odom.known)
    expected = _brute_force_odom(evidence, grid, poses, cells, 0.25, odom.origin)
    np.testing.assert_allclose(odom.logodds[cells[:, 0], cells[:, 1]], expected, atol=1e-12)
    assert np.count_nonzero(np.abs(expected) == LOGODDS_LIMIT) > 10


def test_map_fusion_publishes_the_odom_map_once_a_second() -> None:
    model, _ = known_grid_model(GRID)
    fusion = MapFusion(model.grid, 16)
    time_ns = np.arange(25, dtype=np.int64) * (10**9 // 4)  # 4 Hz for 6 s
    poses = np.column_stack([np.linspace(0, 2, 25), np.zeros(25), np.zeros(25)])
    probabilities = np.repeat(GRID[None], 25, axis=0)
    batch = fusion.fuse(
        time_ns,
        np.full(25, 1.6),
        poses,
        np.zeros((25, 3)),
        probabilities=probabilities,
        evidence=logodds(probabilities),
    )
    assert [i for i, _, _ in batch.maps] == [0, 4, 8, 12, 16, 20, 24]
    assert batch.local_values.shape == (25, 16, 16)
    # the published map at reading 4 is the map right after reading 4: equals fusing 5 readings
    reference = OdomMap(0.25)
    reference.fuse_many(logodds(probabilities[:5]), model.grid, poses[:5])
    _, values, origin = batch.maps[1]
    np.testing.assert_array_equal(origin, reference.origin)
    np.testing.assert_array_equal(values, reference.values)
    np.testing.assert_array_equal(values >= 0, reference.known)


def _bar_map(grid: Grid) -> LocalMap:
    """A 64-cell local map holding a bar of confident occupancy ahead of the robot."""
    local = LocalMap(grid)
    sensor = Grid(8, 0.25)
    bar = np.zeros((8, 8))
    bar[:, 3:5] = 3.0
    for y in (-1.0, 0.0, 1.0):
        pose = np.array([[1.0, y, 0.0]])
        local.fuse(bar[None], Footprints.of(pose, sensor, 0.25), np.zeros((1, 3)))
    return local


def test_many_small_moves_read_out_what_one_move_does() -> None:
    """No resampling error accumulates: 90 turns of 1° or 100 shifts of a tenth of a cell read
    out exactly what one quarter turn or one 10-cell shift does (docs/convert.md)."""
    grid = Grid(64, 0.25)
    for steps in (
        [np.array([0.0, 0.0, math.radians(d)]) for d in range(1, 91)],
        [np.array([0.025 * i, 0.0, 0.0]) for i in range(1, 101)],
    ):
        stepwise, once = _bar_map(grid), _bar_map(grid)
        for pose in steps:
            stepwise.move_to(pose)
        once.move_to(steps[-1])
        np.testing.assert_array_equal(stepwise.values(), once.values())
        assert (stepwise.logodds > 2.9).sum() == 16 * 2  # the whole bar, 4 m by 2 cells, unblurred


def _brute_force_local(
    local: LocalMap,
    evidence: np.ndarray,
    sensor: Grid,
    bodies: np.ndarray,
    mounts: np.ndarray,
) -> list[np.ndarray]:
    """Reference: a dict of lattice cells, forgotten beyond the window's radius at every pose,
    each reading added cell by cell, the body cells read out one by one."""
    res, n = local.grid.resolution, local.grid.cells
    cells: dict[tuple[int, int], float] = {}
    out = []
    for lo, body, mount in zip(evidence, bodies, mounts, strict=True):
        centre = body[:2] / res

        def inside(col: int, row: int, centre: np.ndarray = centre) -> bool:
            return math.hypot(col + 0.5 - centre[0], row + 0.5 - centre[1]) <= local.radius

        cells = {cell: v for cell, v in cells.items() if inside(*cell)}
        sensor_pose = se2.compose(body, mount)
        span = math.ceil(sensor.half_extent * 1.5 / res)
        base = np.floor(sensor_pose[:2] / res).astype(int)
        for col in range(base[0] - span, base[0] + span + 1):
            for row in range(base[1] - span, base[1] + span + 1):
                centre_xy = (np.array([col, row]) + 0.5) * res
                x, y = se2.transform_points(se2.invert(sensor_pose), centre_xy)
                c = math.floor((x + sensor.half_extent) / sensor.resolution)
                r = math.floor((y + sensor.half_extent) / sensor.resolution)
                if 0 <= c < sensor.cells and 0 <= r < sensor.cells and inside(col, row):
                    total = cells.get((col, row), 0.0) + lo[r, c]
                    cells[(col, row)] = min(max(total, -LOGODDS_LIMIT), LOGODDS_LIMIT)
        values = np.full((n, n), np.nan)
        centres = local.grid.cell_centres()
        for r, c in np.ndindex(n, n):
            point = se2.transform_points(body, centres[r, c]) / res
            key = (math.floor(point[0]), math.floor(point[1]))
            values[r, c] = cells.get(key, np.nan)
        out.append(values)
    return out


@pytest.mark.parametrize("read_block", [None, 12 * 12 * 7])  # and in parts of 7 readings
def test_the_local_map_equals_a_brute_force_reference_on_a_random_drive(
    read_block: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    if read_block is not None:
        monkeypatch.setattr("sonarcal.maps.localmap.READ_BLOCK_CELLS", read_block)
    rng = np.random.default_rng(5)
    k = 120
    steps = np.column_stack(
        [rng.normal(0.08, 0.05, k), rng.normal(0, 0.02, k), rng.normal(0, 0.15, k)]
    )
    steps[40] = [3.0, 0.5, 1.0]  # a jump: the whole buffer outside the window is cleared
    poses = np.zeros((k, 3))
    for i in range(1, k):
        poses[i] = se2.compose(poses[i - 1], steps[i])
    mounts = np.tile([0.2, 0.1, 0.3], (k, 1))
    sensor = Grid(6, 0.25)
    evidence = logodds(rng.random((k, 6, 6))) * 2.0  # strong: sums reach the clamp
    local = LocalMap(Grid(12, 0.25))
    sensor_poses = se2.compose(poses, mounts)
    read_out = []
    for start in range(0, k, 50):  # batches of several readings, as convert fuses them
        part = slice(start, start + 50)
        footprints = Footprints.of(sensor_poses[part], sensor, 0.25)
        fused = local.fuse(evidence[part], footprints, poses[part])
        read_out += list(fused)
    expected = _brute_force_local(local, evidence, sensor, poses, mounts)
    for got, want in zip(read_out, expected, strict=True):
        known = ~np.isnan(want)
        np.testing.assert_array_equal(got >= 0, known)
        percent = 100.0 / (1.0 + np.exp(-want[known]))  # float32 sums: rounding may differ by 1
        np.testing.assert_allclose(got[known], percent, atol=0.5 + 0.02)
    final = np.nan_to_num(expected[-1])
    np.testing.assert_allclose(local.logodds, final, atol=1e-5)
    assert np.count_nonzero(np.abs(final) == LOGODDS_LIMIT) > 0


def test_a_batch_of_readings_fuses_bit_for_bit_as_one_reading_at_a_time() -> None:
    """The local map works out a batch's moves together (the read-outs, the cells each move
    leaves, when the buffer shifts); fused one at a time, each reading is a batch of its own. A
    sensor grid wider than the window, mounted ahead and turning, makes cells it covered leave
    the window within a batch, and strong evidence reaches the clamp."""
    rng = np.random.default_rng(11)
    k = 200
    steps = np.column_stack(
        [rng.normal(0.1, 0.05, k), rng.normal(0, 0.03, k), rng.normal(0.05, 0.3, k)]
    )
    steps[120] = [2.0, -1.0, 2.0]  # a jump
    poses = np.zeros((k, 3))
    for i in range(1, k):
        poses[i] = se2.compose(poses[i - 1], steps[i])
    sensor = Grid(10, 0.25)
    sensor_poses = se2.compose(poses, np.tile([0.5, 0.0, 0.0], (k, 1)))
    evidence = logodds(rng.random((k, 10, 10))) * 2.0
    batched, single = LocalMap(Grid(8, 0.25)), LocalMap(Grid(8, 0.25))
    together = batched.fuse(evidence, Footprints.of(sensor_poses, sensor, 0.25), poses)
    apart = [
        single.fuse(evidence[i : i + 1], Footprints.of(sensor_poses[i : i + 1], sensor, 0.25),
                    poses[i : i + 1])[0]
        for i in range(k)
    ]  # fmt: skip
    np.testing.assert_array_equal(together, np.stack(apart))
    np.testing.assert_array_equal(batched.logodds, single.logodds)
    assert np.count_nonzero(np.abs(batched.logodds) == np.float32(LOGODDS_LIMIT)) > 0


def test_odometry_with_nan_is_left_out_of_tf_and_of_the_poses(tmp_path: Path) -> None:
    model, reading = known_grid_model(GRID)
    odometry = [(0.0, 0.0, 0.0, 0.0), (0.5, math.nan, 0.0, 0.0), (1.0, 1.0, 0.0, 0.0)]
    log = write_log(
        tmp_path / "in.mcap",
        odometry=[*odometry, (2.0, 2.0, 0.0, 0.0)],
        readings=[(0.5, reading), (1.5, reading)],
    )
    options = ConvertOptions(map_cells=16, reading_prior="0.5")
    result = convert_logs([log], model, tmp_path / "g.mcap", options, force=False)
    assert result.summary.converted == 2
    tf = [
        (t - T0, m.transforms[0].transform.translation.x)
        for t, m in read_messages(tmp_path / "g.mcap")["/tf"]
    ]
    assert tf == [(0, 0.0), (5 * 10**8, 0.5), (10**9, 1.0), (15 * 10**8, 1.5), (2 * 10**9, 2.0)]
