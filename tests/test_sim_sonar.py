"""The acoustic sensor model: physics cases with known answers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sonarcal.sim import SonarConfig, World, first_echoes, read_range, read_ranges, speed_of_sound
from sonarcal.sim.sonar import J1_ZEROS, beam, bessel_j1, piston_directivity
from sonarcal.sim.world import Surface

BIG = 30.0  # half-size of a room whose walls are far out of range


def _world(*walls: tuple[list[list[float]], float, bool]) -> World:
    """A huge room (out of range) with open walls ``(vertices, reflection, specular)``."""
    room = Surface(
        np.array([[-BIG, -BIG], [BIG, -BIG], [BIG, BIG], [-BIG, BIG]]),
        True,
        np.full(4, 1.0),
        np.full(4, True),
    )
    parts = [
        Surface(np.array(v, dtype=float), False, np.full(len(v) - 1, r), np.full(len(v) - 1, s))
        for v, r, s in walls
    ]
    return World.from_surfaces(room, parts)


def _wall_at(
    distance: float, tilt_deg: float = 0.0, reflection: float = 1.0, specular: bool = True
):
    """A 6 m wall whose normal makes ``tilt_deg`` with the x axis, its foot at (distance, 0)."""
    t = math.radians(tilt_deg)
    along = np.array([-math.sin(t), math.cos(t)]) * 3.0
    foot = np.array([distance * math.cos(t), distance * math.sin(t)])
    return ([list(foot - along), list(foot + along)], reflection, specular)


QUIET = SonarConfig(noise_std=0.0, noise_std_per_m=0.0, quantisation=0.0)
RNG = np.random.default_rng


def test_bessel_j1_and_the_piston_pattern() -> None:
    assert abs(float(bessel_j1(np.array(1.0))) - 0.44005058574493355) < 1e-13
    assert abs(float(bessel_j1(np.array(10.0))) - 0.04347274616886144) < 1e-13
    np.testing.assert_allclose(bessel_j1(np.array(J1_ZEROS)), 0.0, atol=1e-13)
    cfg = SonarConfig()
    b = beam(cfg)
    assert piston_directivity(np.array(0.0), b.ka) == 1.0
    null = float(piston_directivity(np.array(cfg.beam_width / 2), b.ka))
    assert abs(null) < 1e-12  # the first null sits at the nominal half width
    # the rays cover the first side lobe out to the second null, symmetric, one on the axis
    assert b.angles.size == cfg.rays
    assert b.angles[cfg.rays // 2] == 0.0
    assert abs(b.ka * math.sin(b.angles[-1]) - J1_ZEROS[1]) < 1e-9
    assert abs(b.one_way[-1]) < 1e-12


@pytest.mark.parametrize("distance", [0.3, 0.8, 1.5, 2.5, 4.0])
def test_perpendicular_wall_reads_its_distance(distance: float) -> None:
    world = _world(_wall_at(distance))
    assert first_echoes(world, np.zeros((1, 3)), QUIET)[0] == pytest.approx(distance, abs=1e-12)
    cfg = SonarConfig()
    readings = read_ranges(world, np.zeros((2000, 3)), cfg, rng=RNG(1))
    std = cfg.noise_std + cfg.noise_std_per_m * distance
    assert np.isfinite(readings).all()
    assert abs(readings.mean() - distance) < 4 * std / math.sqrt(2000) + cfg.quantisation / 2
    assert readings.std() == pytest.approx(
        math.hypot(std, cfg.quantisation / math.sqrt(12)), rel=0.1
    )


def test_noise_grows_with_range() -> None:
    cfg = dataclasses.replace(QUIET, noise_std=0.002, noise_std_per_m=0.02)
    stds = [
        read_ranges(_world(_wall_at(d)), np.zeros((3000, 3)), cfg, rng=RNG(2)).std()
        for d in (0.5, 2.0, 4.0)
    ]
    for d, s in zip((0.5, 2.0, 4.0), stds, strict=True):
        assert s == pytest.approx(0.002 + 0.02 * d, rel=0.08)


def test_oblique_specular_wall_beyond_the_critical_angle_gives_no_echo() -> None:
    cfg = SonarConfig()
    half = beam(cfg).angles[-1]
    tilt = math.degrees(half + cfg.critical_angle) + 2.0  # no ray meets it within φc
    pose = np.zeros((1, 3))
    assert read_range(_world(_wall_at(1.5, tilt)), pose[0], cfg, rng=RNG(0)) == math.inf
    # the same wall, rough, does echo; and so does the smooth one seen square on
    rough = read_range(_world(_wall_at(1.5, tilt, specular=False)), pose[0], cfg, rng=RNG(0))
    assert 1.5 < rough < 1.5 / math.cos(math.radians(tilt)) + 0.1
    square = read_range(
        _world(_wall_at(1.5, tilt)), np.array([0, 0, math.radians(tilt)]), cfg, rng=RNG(0)
    )
    assert square == pytest.approx(1.5, abs=0.05)


def test_slightly_oblique_specular_wall_reads_the_perpendicular_distance() -> None:
    # the echo comes from the ray nearest the wall's normal, not from the boresight
    echo = first_echoes(_world(_wall_at(2.0, 6.0)), np.zeros((1, 3)), QUIET)[0]
    assert echo == pytest.approx(2.0, rel=2e-4)
    assert echo < 2.0 / math.cos(math.radians(6.0)) - 0.005


def test_temperature_scales_readings_as_the_speed_of_sound() -> None:
    world = _world(_wall_at(3.0))
    warm = read_range(world, np.zeros(3), QUIET, rng=RNG(0))
    cold_cfg = dataclasses.replace(QUIET, air_temperature_c=5.0)
    cold = read_range(world, np.zeros(3), cold_cfg, rng=RNG(0))
    ratio = speed_of_sound(20.0) / speed_of_sound(5.0)
    assert warm == pytest.approx(3.0, abs=1e-12)
    assert cold == pytest.approx(3.0 * ratio, rel=1e-12)
    assert cold > warm  # sound is slower in cold air: the echo is late, the range too long
    assert speed_of_sound(20.0) == pytest.approx(343.2, abs=0.1)


def test_nothing_within_range_gives_plus_inf() -> None:
    cfg = SonarConfig()
    assert read_range(_world(), np.zeros(3), cfg, rng=RNG(0)) == math.inf
    # a wall just beyond max_range is not heard either
    far = read_ranges(_world(_wall_at(cfg.max_range + 0.3)), np.zeros((50, 3)), cfg, rng=RNG(0))
    assert (far == math.inf).all()


def test_too_close_gives_minus_inf() -> None:
    cfg = SonarConfig()
    assert read_range(_world(_wall_at(0.1)), np.zeros(3), cfg, rng=RNG(0)) == -math.inf
    assert read_range(_world(_wall_at(0.3)), np.zeros(3), cfg, rng=RNG(0)) > cfg.min_range


def test_readings_are_quantised() -> None:
    cfg = dataclasses.replace(SonarConfig(), quantisation=0.02)
    poses = np.zeros((200, 3))
    poses[:, 2] = np.linspace(-0.3, 0.3, 200)
    readings = read_ranges(_world(_wall_at(1.7, 0.0, specular=False)), poses, cfg, rng=RNG(3))
    steps = readings / 0.02
    assert np.isfinite(readings).all()
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert len(np.unique(readings)) > 3


def test_weak_reflector_falls_below_the_threshold() -> None:
    cfg = QUIET
    strong = first_echoes(_world(_wall_at(4.0, reflection=1.0)), np.zeros((1, 3)), cfg)[0]
    weak = first_echoes(_world(_wall_at(4.0, reflection=0.01)), np.zeros((1, 3)), cfg)[0]
    assert strong == pytest.approx(4.0)
    assert weak == math.inf
    # lowering the threshold by enough makes it audible again (-62 dB at 4 m, ρ = 0.01)
    low = dataclasses.replace(cfg, threshold_db=-70.0)
    assert first_echoes(_world(_wall_at(4.0, reflection=0.01)), np.zeros((1, 3)), low)[0] < 4.1


def test_off_axis_object_seen_inside_the_beam_only() -> None:
    post = lambda deg: ([  # noqa: E731  a 10 cm rough post 1 m away at `deg` off axis
        [math.cos(math.radians(deg)) - 0.05 * math.sin(math.radians(deg)),
         math.sin(math.radians(deg)) + 0.05 * math.cos(math.radians(deg))],
        [math.cos(math.radians(deg)) + 0.05 * math.sin(math.radians(deg)),
         math.sin(math.radians(deg)) - 0.05 * math.cos(math.radians(deg))],
    ], 1.0, False)  # fmt: skip
    seen = [first_echoes(_world(post(d)), np.zeros((1, 3)), QUIET)[0] for d in (0, 8, 35)]
    assert seen[0] == pytest.approx(1.0, abs=1e-3)
    assert seen[1] == pytest.approx(1.0, abs=2e-3)
    assert seen[2] == math.inf  # beyond the sampled beam


def test_corner_returns_an_echo_that_single_walls_do_not() -> None:
    # two smooth walls meeting at (2, 0) at right angles, seen at 45° to each
    corner = ([[2 - 2.0, -2.0], [2.0, 0.0], [2 - 2.0, 2.0]], 1.0, True)
    world = _world(corner)
    on = first_echoes(world, np.zeros((1, 3)), QUIET)[0]
    off = first_echoes(
        world, np.zeros((1, 3)), dataclasses.replace(QUIET, corner_reflections=False)
    )[0]
    assert off == math.inf
    assert on == pytest.approx(2.0, rel=0.02)  # the corner reads as its apex


def test_batched_readings_equal_single_ones() -> None:
    world = _world(_wall_at(1.0, 10.0, 0.7, False), _wall_at(2.5, -20.0, 0.9, True))
    rng = np.random.default_rng(5)
    poses = np.column_stack([rng.uniform(-0.5, 0.5, (40, 2)), rng.uniform(-1, 1, 40)])
    batch = first_echoes(world, poses, QUIET)
    one = np.array([first_echoes(world, p[None], QUIET)[0] for p in poses])
    np.testing.assert_array_equal(batch, one)
    assert np.isfinite(batch).sum() > 20
