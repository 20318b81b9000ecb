"""Mapping drives: continuous, 10 Hz, 0.3–0.5 m/s, turning away before bumping, deterministic."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from sonarcal.demo import data_file
from sonarcal.errors import InputError
from sonarcal.sim.config import EXACT_ODOMETRY, default_config, with_overrides
from sonarcal.sim.files import load_world
from sonarcal.sim.mapping import run_mapping_drive
from sonarcal.sim.simulator import run_simulation
from sonarcal.sim.world import random_world
from tests.conftest import assert_clean_error, run_sonarcal


def _drive(seconds: float, *, style: str = "wander", seed: int = 1, exact: bool = False) -> list:
    extra = EXACT_ODOMETRY if exact else {}
    cfg = with_overrides(
        default_config(), **{"mapping.duration": seconds, "mapping.style": style}, **extra
    )
    return list(run_mapping_drive(cfg, seed=seed, world=load_world(data_file("demo_world.toml"))))


@pytest.mark.parametrize("style", ["wander", "wall-follow"])
def test_a_drive_moves_at_its_speed_reads_at_10_hz_and_rarely_bumps(style: str) -> None:
    episodes = _drive(60.0, style=style)
    assert len(episodes) == 600
    times = np.array([e.reading_time for e in episodes])
    np.testing.assert_allclose(np.diff(times), 0.1, atol=1e-9)
    true = np.array([e.pose_true[0] for e in episodes])
    step = np.hypot(*np.diff(true[:, :2], axis=0).T)
    moving = step > 1e-9
    assert moving.mean() > 0.5  # mostly driving, not turning on the spot
    assert step.max() <= 0.04 + 1e-9  # 0.4 m/s at 10 Hz
    assert np.median(step[moving]) == pytest.approx(0.04)
    bumps = sum(e.contact_time is not None for e in episodes)
    assert bumps <= 2  # at most one a half-minute
    assert len({(int(x // 0.5), int(y // 0.5)) for x, y in true[:, :2]}) > 10  # it gets about


def test_the_same_seed_gives_the_same_drive_and_another_seed_another() -> None:
    a, b, c = _drive(10.0), _drive(10.0), _drive(10.0, seed=2)
    for x, y in zip(a, b, strict=True):
        assert x.reading_range == y.reading_range or (np.isnan(x.reading_range))
        np.testing.assert_array_equal(x.pose_odom, y.pose_odom)
        np.testing.assert_array_equal(x.pose_true, y.pose_true)
    assert not np.array_equal(a[-1].pose_true, c[-1].pose_true)


def test_exact_odometry_follows_the_truth_and_default_odometry_drifts() -> None:
    exact, noisy = _drive(30.0, exact=True), _drive(30.0)
    start = exact[0].pose_true[0]
    c, s = np.cos(start[2]), np.sin(start[2])
    for e in exact:  # odom = truth seen from the start pose
        d = e.pose_true[:, :2] - start[:2]
        np.testing.assert_allclose(
            e.pose_odom[:, :2],
            np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], 1),
            atol=1e-9,
        )
    assert not np.allclose(noisy[-1].pose_odom, exact[-1].pose_odom, atol=1e-3)


def test_random_worlds_are_driven_without_many_bumps() -> None:
    cfg = with_overrides(default_config(), **{"mapping.duration": 30.0})
    bumps = 0
    for seed in range(3):
        world = random_world(cfg.world, rng=np.random.default_rng(seed))
        bumps += sum(
            e.contact_time is not None for e in run_mapping_drive(cfg, seed=seed, world=world)
        )
    assert bumps <= 3


def test_a_zero_duration_is_refused() -> None:
    with pytest.raises(InputError, match=r"mapping\.duration"):
        next(run_mapping_drive(default_config(), seed=0))


def test_simulate_refuses_a_mapping_drive_too_short_for_a_reading(tmp_path: Path) -> None:
    """--mapping 0 used to run 2000 sense-and-drive episodes without a word."""
    zero = run_sonarcal("simulate", "-o", tmp_path / "z.mcap", "--mapping", "0")
    assert zero.returncode == 2
    assert "Invalid value for '--mapping': 0 is not in the range x>0.0" in zero.stderr
    short = run_sonarcal("simulate", "-o", tmp_path / "s.mcap", "--mapping", "0.001")
    assert assert_clean_error(short) == (
        "error: a mapping drive needs mapping.duration ≥ 1 / sonar rate, got 0.001"
    )
    assert list(tmp_path.iterdir()) == []


def test_simulate_writes_a_mapping_drive(tmp_path: Path) -> None:
    path = tmp_path / "drive.mcap"
    result = run_sonarcal("simulate", "-o", path, "--mapping", 5, "--seed", 2, "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["episodes"] == 50
    counts: dict[str, int] = {}
    with AnyReader([path]) as reader:
        for connection, _, _ in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert counts["/sonar/range"] == 50
    assert counts["/ground_truth/map"] == 1
    assert counts["/ground_truth/pose"] >= 50


def test_straight_first_drives_the_first_segment_along_the_boresight() -> None:
    cfg = with_overrides(default_config(), **{"drive.straight_first": 1.0})
    episodes = list(run_simulation(cfg, episodes=30, seed=4))
    for e in episodes:
        if e.motion_time.shape[0] > 1:  # the first sample after the reading: no turn was made
            d = e.pose_true[1, :2] - e.pose_true[0, :2]
            heading = np.arctan2(d[1], d[0])
            assert abs(np.angle(np.exp(1j * (heading - e.pose_true[0, 2])))) < 1e-6
    plain = list(run_simulation(default_config(), episodes=30, seed=4))
    turned = [abs(e.pose_true[1, 2] - e.pose_true[0, 2]) > 1e-9 for e in plain]
    assert sum(turned) > 20  # the default turns to a random heading first
