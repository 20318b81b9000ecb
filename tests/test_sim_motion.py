"""The robot's straight drives with collision, and the odometry error model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sonarcal.sim import OdometryConfig, World, dead_reckon, drive, odometry_increments
from sonarcal.sim.motion import compose, wrap_angle
from sonarcal.sim.world import Surface

EXACT = OdometryConfig(
    distance_scale_error=0.0,
    rotation_scale_error=0.0,
    curvature_error=0.0,
    distance_noise=0.0,
    rotation_noise=0.0,
    drive_yaw_noise=0.0,
)


def _box_room(size: float = 4.0) -> World:
    v = np.array([[0.0, 0.0], [size, 0.0], [size, size], [0.0, size]])
    return World.from_surfaces(Surface(v, True, np.ones(4), np.ones(4, dtype=bool)), [])


def test_drive_stops_at_the_wall_with_the_contact_on_the_perimeter() -> None:
    world = _box_room()
    result = drive(world, np.array([1.0, 2.0, 0.0]), 5.0, radius=0.25, speed=0.5)
    assert result.collided
    assert result.distance == pytest.approx(2.75)
    assert result.duration == pytest.approx(5.5)
    np.testing.assert_allclose(result.pose, [3.75, 2.0, 0.0])
    assert result.contact_map is not None
    assert result.contact_base is not None
    np.testing.assert_allclose(result.contact_map, [4.0, 2.0])
    np.testing.assert_allclose(result.contact_base, [0.25, 0.0], atol=1e-12)


def test_drive_backwards_and_obliquely() -> None:
    world = _box_room()
    back = drive(world, np.array([2.0, 2.0, 0.0]), -5.0, radius=0.25)
    np.testing.assert_allclose(back.pose, [0.25, 2.0, 0.0])
    assert back.contact_base is not None
    np.testing.assert_allclose(back.contact_base, [-0.25, 0.0], atol=1e-12)
    yaw = math.radians(60.0)
    slant = drive(world, np.array([2.0, 1.0, yaw]), 10.0, radius=0.25)
    assert slant.collided
    assert slant.contact_base is not None
    assert slant.contact_map is not None
    # hits the top wall y = 4: the centre stops 0.25 below it, the touch is at +30° in base_link
    assert slant.pose[1] == pytest.approx(3.75)
    assert np.linalg.norm(slant.contact_base) == pytest.approx(0.25)
    assert math.atan2(slant.contact_base[1], slant.contact_base[0]) == pytest.approx(
        math.radians(30)
    )
    assert slant.contact_map[1] == pytest.approx(4.0)


def test_free_drive_reaches_its_goal() -> None:
    result = drive(_box_room(), np.array([1.0, 1.0, math.pi / 4]), 1.0, radius=0.25)
    assert not result.collided
    assert result.contact_base is None
    np.testing.assert_allclose(result.pose[:2], [1 + math.sqrt(0.5), 1 + math.sqrt(0.5)])


def test_exact_odometry_integrates_turns_and_drives_exactly() -> None:
    # a 1 m square driven as turn-drive increments, cut into uneven pieces
    ds, dyaw = [], []
    for _ in range(4):
        ds += [0.3, 0.7, 0.0]
        dyaw += [0.0, 0.0, math.pi / 2]
    ds_o, dyaw_o = odometry_increments(
        np.array(ds), np.array(dyaw), EXACT, rng=np.random.default_rng(0)
    )
    np.testing.assert_array_equal(ds_o, ds)
    poses = dead_reckon(ds_o, dyaw_o, np.array([1.0, 2.0, 0.0]))
    np.testing.assert_allclose(poses[-1], [1.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(poses[1], [2.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(poses[4], [2.0, 3.0, math.pi / 2], atol=1e-12)


def test_systematic_errors_scale_with_distance_and_angle() -> None:
    cfg = OdometryConfig(
        distance_scale_error=0.03, rotation_scale_error=-0.05, curvature_error=0.0,
        distance_noise=0.0, rotation_noise=0.0, drive_yaw_noise=0.0,
    )  # fmt: skip
    ds_o, dyaw_o = odometry_increments(
        np.array([2.0, 0.0]), np.array([0.0, 1.0]), cfg, rng=np.random.default_rng(0)
    )
    np.testing.assert_allclose(ds_o, [2.06, 0.0])
    np.testing.assert_allclose(dyaw_o, [0.0, 0.95])


def test_curvature_error_bends_a_straight_drive() -> None:
    cfg = OdometryConfig(
        distance_scale_error=0.0, rotation_scale_error=0.0, curvature_error=0.1,
        distance_noise=0.0, rotation_noise=0.0, drive_yaw_noise=0.0,
    )  # fmt: skip
    ds_o, dyaw_o = odometry_increments(
        np.full(1000, 0.002), np.zeros(1000), cfg, rng=np.random.default_rng(0)
    )
    end = dead_reckon(ds_o, dyaw_o, np.zeros(3))[-1]
    # an arc of curvature 0.1 /m over 2 m: heading 0.2 rad, end point on the circle
    assert end[2] == pytest.approx(0.2)
    assert end[0] == pytest.approx(math.sin(0.2) / 0.1, rel=1e-6)
    assert end[1] == pytest.approx((1 - math.cos(0.2)) / 0.1, rel=1e-5)


@pytest.mark.parametrize("pieces", [1, 50])
def test_random_drift_variance_grows_linearly_whatever_the_sampling(pieces: int) -> None:
    cfg = OdometryConfig(
        distance_scale_error=0.0, rotation_scale_error=0.0, curvature_error=0.0,
        distance_noise=0.02, rotation_noise=0.03, drive_yaw_noise=0.0,
    )  # fmt: skip
    rng = np.random.default_rng(7)
    runs = 4000
    for metres in (1.0, 4.0):
        ds = np.full(runs * pieces, metres / pieces)
        ds_o, _ = odometry_increments(ds, np.zeros_like(ds), cfg, rng=rng)
        err = ds_o.reshape(runs, pieces).sum(axis=1) - metres
        assert err.std() == pytest.approx(0.02 * math.sqrt(metres), rel=0.06)
        turn = np.full(runs * pieces, metres / pieces)  # turning `metres` radians
        _, dy_o = odometry_increments(np.zeros_like(turn), turn, cfg, rng=rng)
        err = dy_o.reshape(runs, pieces).sum(axis=1) - metres
        assert err.std() == pytest.approx(0.03 * math.sqrt(metres), rel=0.06)


def test_compose_and_wrap() -> None:
    out = compose(np.array([[1.0, 1.0, math.pi / 2]]), np.array([0.2, 0.1, math.pi]))
    np.testing.assert_allclose(out, [[0.9, 1.2, -math.pi / 2]], atol=1e-12)
    np.testing.assert_allclose(
        wrap_angle(np.array([math.pi, -math.pi, 3 * math.pi + 0.5])),
        [-math.pi, -math.pi, -math.pi + 0.5],
    )
