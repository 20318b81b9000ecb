"""Sense-and-drive as a whole: timing, collisions, odometry, worlds and determinism."""

from __future__ import annotations

import itertools
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from sonarcal.errors import InputError
from sonarcal.sim import (
    Episode,
    SimConfig,
    SimulationStats,
    World,
    configured_world,
    default_config,
    first_echoes,
    load_world,
    run_simulation,
    with_overrides,
)
from sonarcal.sim.config import EXACT_ODOMETRY
from sonarcal.sim.geometry import point_segment_distance
from sonarcal.sim.motion import compose, wrap_angle

EXAMPLE = Path(str(resources.files("sonarcal") / "data" / "example_world.toml"))


def _run(cfg: SimConfig, episodes: int, seed: int = 0, world: World | None = None) -> list[Episode]:
    """The episodes in ``world``, by default the one ``cfg`` names (read as the CLI reads it)."""
    world = configured_world(cfg) if world is None else world
    return list(run_simulation(cfg, episodes=episodes, seed=seed, world=world))


def _world_of(episodes: list[Episode]) -> list[World]:
    current: World | None = None
    per: list[World] = []
    for ep in episodes:
        current = ep.world if ep.world is not None else current
        assert current is not None
        per.append(current)
    return per


@pytest.fixture(scope="module")
def relocate_run() -> list[Episode]:
    return _run(with_overrides(default_config(), world__world_every=40), 300, seed=11)


@pytest.fixture(scope="module")
def reverse_run() -> list[Episode]:
    cfg = with_overrides(default_config(), world__world_every=40, drive__after_collision="reverse")
    return _run(cfg, 300, seed=12)


@pytest.mark.parametrize("run", ["relocate_run", "reverse_run"])
def test_times_are_strictly_increasing_and_readings_at_rest(
    run: str, request: pytest.FixtureRequest
) -> None:
    episodes: list[Episode] = request.getfixturevalue(run)
    cfg = default_config()
    previous_end = 0.0
    for ep in episodes:
        t = ep.motion_time
        k = t.shape[0]
        assert ep.pose_odom.shape == ep.pose_true.shape == ep.twist_base.shape == (k, 3)
        assert t[0] == ep.reading_time
        assert ep.reading_time == pytest.approx(previous_end + cfg.drive.pause, abs=1e-9)
        assert (np.diff(t) > 1e-7).all()
        # at rest at the reading; sampled at least at odom_rate_hz while moving
        assert (ep.twist_base[0] == 0).all()
        assert np.diff(t).max() <= 1.0 / cfg.drive.odom_rate_hz + 1e-9
        previous_end = float(t[-1])
    assert episodes[0].reading_time == pytest.approx(cfg.drive.pause)


@pytest.mark.parametrize("run", ["relocate_run", "reverse_run"])
def test_true_motion_is_turns_and_straight_drives_at_the_set_rates(
    run: str, request: pytest.FixtureRequest
) -> None:
    episodes: list[Episode] = request.getfixturevalue(run)
    cfg = default_config()
    for ep in episodes:
        dt = np.diff(ep.motion_time)
        step = np.hypot(*np.diff(ep.pose_true[:, :2], axis=0).T)
        turn = np.abs(wrap_angle(np.diff(ep.pose_true[:, 2])))
        moving, turning = step > 1e-12, turn > 1e-12
        assert not (moving & turning).any()  # never both at once
        np.testing.assert_allclose(step[moving] / dt[moving], cfg.robot.speed, rtol=1e-6)
        np.testing.assert_allclose(turn[turning] / dt[turning], cfg.robot.turn_rate, rtol=1e-6)
        assert 1 <= ep.segments <= cfg.drive.segments


@pytest.mark.parametrize("run", ["relocate_run", "reverse_run"])
def test_the_disc_never_overlaps_the_world_and_contacts_are_exact(
    run: str, request: pytest.FixtureRequest
) -> None:
    episodes: list[Episode] = request.getfixturevalue(run)
    radius = default_config().robot.radius
    collisions = 0
    for ep, world in zip(episodes, _world_of(episodes), strict=True):
        clearance = point_segment_distance(ep.pose_true[:, :2], world.segments).min(axis=1)
        assert (clearance >= radius - 1e-7).all()
        if ep.contact_time is None:
            assert ep.contact_base is None
            continue
        collisions += 1
        assert ep.contact_base is not None
        (k,) = np.flatnonzero(ep.motion_time == ep.contact_time)  # a sample exactly at it
        assert np.linalg.norm(ep.contact_base) == pytest.approx(radius, abs=1e-12)
        pose = ep.pose_true[k]
        point = compose(pose, np.array([*ep.contact_base, 0.0]))[:2]
        assert point_segment_distance(point[None], world.segments).min() < 1e-6
        assert clearance[k] == pytest.approx(radius, abs=1e-6)
        # the bumper is ahead of the motion, never behind it
        assert ep.contact_base[0] >= -1e-9
        if run == "relocate_run":
            assert k == ep.motion_time.shape[0] - 1
    assert collisions > len(episodes) // 3


def test_relocation_jumps_the_truth_but_not_the_odometry(relocate_run: list[Episode]) -> None:
    jumps = 0
    for prev, ep in itertools.pairwise(relocate_run):
        np.testing.assert_array_equal(ep.pose_odom[0], prev.pose_odom[-1])
        moved = np.hypot(*(ep.pose_true[0, :2] - prev.pose_true[-1, :2]))
        if prev.contact_time is not None or ep.world is not None:
            jumps += moved > 1e-6
        else:
            assert moved < 1e-12  # continues where it stopped (up to rounding)
    assert jumps > 50


def test_reverse_backs_off_after_each_contact(reverse_run: list[Episode]) -> None:
    cfg = default_config()
    backed = 0
    for prev, ep in itertools.pairwise(reverse_run):
        np.testing.assert_array_equal(ep.pose_odom[0], prev.pose_odom[-1])
        if ep.world is None:
            np.testing.assert_allclose(ep.pose_true[0], prev.pose_true[-1], atol=1e-12)
        if prev.contact_time is not None:
            k = int(np.flatnonzero(prev.motion_time == prev.contact_time)[0])
            back = np.hypot(*(prev.pose_true[-1, :2] - prev.pose_true[k, :2]))
            assert back <= cfg.drive.reverse_distance + 1e-9
            backed += back == pytest.approx(cfg.drive.reverse_distance)
            assert (prev.twist_base[k + 1 :, 0] < 0).all()  # driving backwards
    assert backed > 30


def _odom_to_true_offsets(episodes: list[Episode]) -> list[np.ndarray]:
    """For every sample, the rigid transform taking the odom pose onto the true pose."""
    out = []
    for ep in episodes:
        dyaw = wrap_angle(ep.pose_true[:, 2] - ep.pose_odom[:, 2])
        c, s = np.cos(dyaw), np.sin(dyaw)
        ox, oy = ep.pose_odom[:, 0], ep.pose_odom[:, 1]
        tx = ep.pose_true[:, 0] - (c * ox - s * oy)
        ty = ep.pose_true[:, 1] - (s * ox + c * oy)
        out.append(np.stack([tx, ty, dyaw], axis=1))
    return out


@pytest.mark.parametrize("mode", ["relocate", "reverse"])
def test_exact_odometry_tracks_the_truth_up_to_the_odom_frame(mode: str) -> None:
    cfg = with_overrides(default_config(), drive__after_collision=mode, **EXACT_ODOMETRY)
    episodes = _run(cfg, 120, seed=5)
    offsets = _odom_to_true_offsets(episodes)
    groups: list[list[np.ndarray]] = [[]]
    for prev, ep, off in zip([None, *episodes], episodes, offsets, strict=False):
        relocated = prev is not None and (
            ep.world is not None or (mode == "relocate" and prev.contact_time is not None)
        )
        if relocated:
            groups.append([])
        groups[-1].append(off)
    for group in groups:
        both = np.concatenate(group)
        spread = np.ptp(both[:, :2], axis=0).max()
        assert spread < 1e-9
        assert np.ptp(np.unwrap(both[:, 2])) < 1e-9
    assert len(groups) > (5 if mode == "relocate" else 1)
    # and the measured twist integrates to the odometry
    for ep in episodes:
        dt = np.diff(ep.motion_time)
        step = np.hypot(*np.diff(ep.pose_odom[:, :2], axis=0).T)
        np.testing.assert_allclose(np.abs(ep.twist_base[1:, 0]) * dt, step, atol=1e-9)
        turn = wrap_angle(np.diff(ep.pose_odom[:, 2]))
        np.testing.assert_allclose(ep.twist_base[1:, 2] * dt, turn, atol=1e-9)
        assert (ep.twist_base[:, 1] == 0).all()


def test_odometry_drift_grows_with_distance() -> None:
    cfg = with_overrides(
        default_config(), drive__after_collision="reverse", world__file=str(EXAMPLE)
    )
    episodes = _run(cfg, 400, seed=2)
    offsets = np.concatenate(_odom_to_true_offsets(episodes))
    travelled = np.concatenate(
        [
            [0.0],
            np.cumsum(
                np.hypot(*np.diff(np.concatenate([e.pose_true[:, :2] for e in episodes]), axis=0).T)
            ),
        ]
    )
    drift = np.hypot(*(offsets[:, :2] - offsets[0, :2]).T)
    early = drift[travelled < 0.1 * travelled[-1]].mean()
    late = drift[travelled > 0.9 * travelled[-1]].mean()
    assert drift[0] == 0.0
    assert late > 5 * early
    assert late > 0.05
    assert np.ptp(np.unwrap(offsets[:, 2])) > 0.05  # heading drifts too


def test_worlds_change_every_world_every_episodes(relocate_run: list[Episode]) -> None:
    starts = [ep.index for ep in relocate_run if ep.world is not None]
    assert starts == list(range(0, 300, 40))
    worlds = [ep.world for ep in relocate_run if ep.world is not None]
    assert all(w is not None for w in worlds)
    sizes = {tuple(w.bounds.tolist()) for w in worlds if w is not None}
    assert len(sizes) == len(worlds)
    assert [ep.index for ep in relocate_run] == list(range(300))


def test_a_world_file_serves_every_episode() -> None:
    world = load_world(EXAMPLE)
    cfg = with_overrides(default_config(), world__world_every=10)
    episodes = _run(cfg, 60, world=world)
    assert episodes[0].world is world
    assert all(ep.world is None for ep in episodes[1:])
    from_config = _run(with_overrides(cfg, world__file=str(EXAMPLE)), 60)
    np.testing.assert_array_equal(
        np.concatenate([e.pose_true for e in episodes]),
        np.concatenate([e.pose_true for e in from_config]),
    )


def test_readings_agree_with_the_sensor_model() -> None:
    cfg = with_overrides(
        default_config(),
        sonar__noise_std=0.0,
        sonar__noise_std_per_m=0.0,
        sonar__quantisation=0.0,
        sonar__mount=[0.1, 0.05, 0.3],
    )
    episodes = _run(cfg, 150, seed=4)
    for ep, world in zip(episodes, _world_of(episodes), strict=True):
        np.testing.assert_allclose(
            ep.sensor_pose_true, compose(ep.pose_true[0], np.array([0.1, 0.05, 0.3])), atol=1e-12
        )
        echo = first_echoes(world, ep.sensor_pose_true[None], cfg.sonar)[0]
        want = echo if cfg.sonar.min_range <= echo <= cfg.sonar.max_range else math.inf
        want = -math.inf if echo < cfg.sonar.min_range else want
        assert ep.reading_range == pytest.approx(want, abs=1e-12)
    ranges = np.array([ep.reading_range for ep in episodes])
    assert 0.3 < np.isfinite(ranges).mean() < 0.95


def test_same_seed_same_arrays_other_seed_other_arrays() -> None:
    cfg = with_overrides(default_config(), world__world_every=30)
    a, b, c = _run(cfg, 90, seed=3), _run(cfg, 90, seed=3), _run(cfg, 90, seed=4)
    for x, y in zip(a, b, strict=True):
        for name in ("motion_time", "pose_odom", "twist_base", "pose_true", "sensor_pose_true"):
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name))
        assert (x.reading_range, x.contact_time, x.segments) == (
            y.reading_range,
            y.contact_time,
            y.segments,
        )
    assert not np.array_equal(a[0].pose_true, c[0].pose_true)
    assert [e.reading_range for e in a] != [e.reading_range for e in c]


def test_a_shorter_run_is_a_prefix_of_a_longer_one() -> None:
    cfg = with_overrides(default_config(), world__world_every=300)
    short, long = _run(cfg, 270, seed=8), _run(cfg, 400, seed=8)
    for x, y in zip(short, long, strict=False):
        np.testing.assert_array_equal(x.pose_odom, y.pose_odom)
        assert x.reading_range == y.reading_range


def test_seed_sequence_entropy_reproduces_an_unseeded_run() -> None:
    ss = np.random.SeedSequence()
    cfg = default_config()
    a = _run(cfg, 20, seed=ss.entropy)  # type: ignore[arg-type]
    b = list(run_simulation(cfg, episodes=20, seed=np.random.SeedSequence(ss.entropy)))
    np.testing.assert_array_equal(a[-1].pose_odom, b[-1].pose_odom)


def test_arrays_are_read_only_and_stats_count() -> None:
    episodes = _run(default_config(), 50)
    with pytest.raises(ValueError, match="read-only"):
        episodes[0].pose_true[0, 0] = 1.0
    stats = SimulationStats()
    for ep in episodes:
        stats.add(ep)
    summary = stats.to_dict()
    assert summary["episodes"] == 50
    assert summary["worlds"] == 1
    assert summary["collisions"] == sum(e.contact_time is not None for e in episodes)
    assert summary["no_echo"] == sum(e.reading_range == math.inf for e in episodes)
    assert summary["odometry_samples"] == sum(e.motion_time.size for e in episodes)
    assert summary["duration_s"] == episodes[-1].motion_time[-1]


def test_bad_arguments() -> None:
    with pytest.raises(InputError, match="episodes must be a non-negative integer"):
        list(run_simulation(default_config(), episodes=-1))
    assert list(run_simulation(default_config(), episodes=0)) == []
    named = with_overrides(default_config(), world__file="/nonexistent.toml")
    with pytest.raises(InputError, match=r"names the world file /nonexistent\.toml"):
        list(run_simulation(named, episodes=1))  # the pure core reads no file
    with pytest.raises(InputError, match=r"world file .* cannot be read"):
        configured_world(named)


def test_one_segment_episodes_and_slow_odometry() -> None:
    cfg = with_overrides(default_config(), drive__segments=1, drive__odom_rate_hz=0.5)
    episodes = _run(cfg, 80, seed=6)
    assert all(ep.segments == 1 for ep in episodes)
    for ep in episodes:
        assert (np.diff(ep.motion_time) > 0).all()
        assert ep.motion_time.size <= 2 + 1 + int((ep.motion_time[-1] - ep.reading_time) * 0.5) + 1


@pytest.mark.parametrize(("mode", "count"), [("relocate", 256), ("relocate", 37), ("reverse", 120)])
def test_batched_planning_equals_driving_one_segment_at_a_time(mode: str, count: int) -> None:
    """The speculative, windowed collision tests give exactly the naive sequential outcome."""
    from sonarcal.sim import drive, random_world, sample_free_pose
    from sonarcal.sim import simulator as sim
    from sonarcal.sim.world import sample_free_poses

    cfg = with_overrides(default_config(), drive__after_collision=mode)
    world = random_world(cfg.world, rng=np.random.default_rng(21))
    start = sample_free_pose(world, 0.25, rng=np.random.default_rng(22))
    state = sim._State(time=0.0, odom=np.zeros(3), pose=start.copy())
    plan = sim._plan_chunk(
        cfg, world, state, count,
        path_rng=np.random.default_rng(1), pose_rng=np.random.default_rng(2),
    )  # fmt: skip
    # the same draws, replayed by hand
    u = np.random.default_rng(1).random((count, cfg.drive.segments, 2))
    turns = (2.0 * u[..., 0] - 1.0) * math.pi
    lengths = 0.2 + 1.3 * u[..., 1]
    pool = (
        sample_free_poses(world, 0.25, sim.CHUNK, rng=np.random.default_rng(2), clearance=0.05)
        if mode == "relocate"
        else None
    )
    pose = start.copy()
    for e in range(count):
        np.testing.assert_allclose(plan.readings[e, :2], pose[:2], atol=1e-9)
        assert wrap_angle(plan.readings[e, 2] - pose[2]) == pytest.approx(0.0, abs=1e-9)
        hit = None
        for i in range(cfg.drive.segments):
            pose = np.array([pose[0], pose[1], pose[2] + turns[e, i]])
            result = drive(world, pose, lengths[e, i], radius=0.25)
            pose = result.pose
            if result.collided:
                hit = (i, result)
                break
        if hit is None:
            assert plan.contact_event[e] == -1
            assert plan.segments[e] == cfg.drive.segments
            continue
        i, result = hit
        assert plan.segments[e] == i + 1
        assert result.contact_map is not None
        assert result.contact_base is not None
        np.testing.assert_allclose(plan.contact_map[e], result.contact_map, atol=1e-9)
        np.testing.assert_allclose(plan.contact_base[e], result.contact_base, atol=1e-9)
        if mode == "relocate":
            assert pool is not None
            pose = pool[e].copy()
        else:
            back = drive(world, pose, -cfg.drive.reverse_distance, radius=0.25)
            dist = back.distance - sim.BACKOFF_MARGIN if back.collided else back.distance
            pose = np.array(
                [
                    *(pose[:2] - max(dist, 0.0) * np.array([math.cos(pose[2]), math.sin(pose[2])])),
                    pose[2],
                ]
            )
    assert (plan.contact_event >= 0).sum() > count // 3
