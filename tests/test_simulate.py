"""`sonarcal simulate` end to end: a real MCAP log that rosbags and mcap read back correctly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from sonarcal.logs.simlog import SimulationSummary, write_simulation_log
from sonarcal.sim.config import default_config
from tests.conftest import assert_clean_error, assert_same_bytes, run_sonarcal

EPISODES = 40


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sim") / "log.mcap"
    result = run_sonarcal("simulate", "-o", path, "--episodes", EPISODES, "--seed", 3, "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["episodes"] == EPISODES
    assert summary["output"] == str(path)
    assert 0 < summary["collisions"] <= EPISODES
    return path


def _messages(path: Path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path]) as reader:
        for connection, timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (timestamp, reader.deserialize(raw, connection.msgtype))
            )
    return out


def test_rosbags_reads_every_topic_with_its_type(log: Path) -> None:
    with AnyReader([log]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types == {
        "/sonar/range": "sensor_msgs/msg/Range",
        "/odom": "nav_msgs/msg/Odometry",
        "/bumper/contact": "geometry_msgs/msg/PointStamped",
        "/tf": "tf2_msgs/msg/TFMessage",
        "/tf_static": "tf2_msgs/msg/TFMessage",
        "/ground_truth/pose": "geometry_msgs/msg/PoseStamped",
        "/ground_truth/map": "nav_msgs/msg/OccupancyGrid",
    }


def test_messages_decode_to_the_right_values(log: Path) -> None:
    messages = _messages(log)
    sonar = default_config().sonar
    ranges = messages["/sonar/range"]
    assert len(ranges) == EPISODES
    for time_ns, msg in ranges:
        assert msg.header.frame_id == "sonar"
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == time_ns
        assert msg.radiation_type == 0
        assert msg.min_range == pytest.approx(sonar.min_range)
        assert msg.max_range == pytest.approx(sonar.max_range)
        assert msg.range == np.inf or sonar.min_range <= msg.range <= sonar.max_range
    for time_ns, msg in messages["/odom"]:
        assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == time_ns
        q = msg.pose.pose.orientation
        assert q.z**2 + q.w**2 == pytest.approx(1.0)
    radius = default_config().robot.radius
    for _, msg in messages["/bumper/contact"]:
        assert msg.header.frame_id == "base_link"
        assert np.hypot(msg.point.x, msg.point.y) == pytest.approx(radius, abs=1e-9)
    ((_, static),) = messages["/tf_static"]
    (transform,) = static.transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ("base_link", "sonar")
    assert len(messages["/tf"]) == len(messages["/odom"]) == len(messages["/ground_truth/pose"])
    maps = messages["/ground_truth/map"]
    assert len(maps) == 1  # 40 episodes, a new world every 100
    grid = maps[0][1]
    assert grid.info.resolution == pytest.approx(default_config().world.map_resolution)
    assert grid.data.size == grid.info.width * grid.info.height
    assert set(np.unique(grid.data).tolist()) <= {-1, 0, 100}


def test_mcap_profile_schemas_channels_statistics_and_metadata(log: Path) -> None:
    with log.open("rb") as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    range_schema = next(s for s in summary.schemas.values() if s.name == "sensor_msgs/msg/Range")
    assert b"MSG: std_msgs/Header" in range_schema.data  # dependencies are included
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert "offered_qos_profiles" in channel.metadata
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
    assert summary.statistics.message_count == sum(
        summary.statistics.channel_message_counts.values()
    )
    assert len(summary.chunk_indexes) > 1  # flushed periodically, so a killed run keeps chunks
    record = metadata["sonarcal"]
    assert record["seed"] == "3"
    assert json.loads(record["config"])["sonar"]["max_range"] == default_config().sonar.max_range


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path: Path) -> None:
    for name, seed in (("a", 1), ("b", 1), ("c", 2)):
        result = run_sonarcal(
            "simulate", "-o", tmp_path / f"{name}.mcap", "--episodes", 5, "--seed", seed
        )
        assert result.returncode == 0, result.stderr
    assert_same_bytes(tmp_path / "a.mcap", tmp_path / "b.mcap")
    assert (tmp_path / "a.mcap").read_bytes() != (tmp_path / "c.mcap").read_bytes()


def test_an_existing_output_is_refused_and_kept(tmp_path: Path) -> None:
    target = tmp_path / "mine.mcap"
    target.write_bytes(b"precious")
    result = run_sonarcal("simulate", "-o", target, "--episodes", 2)
    assert "--force" in assert_clean_error(result)
    assert target.read_bytes() == b"precious"
    forced = run_sonarcal("simulate", "-o", target, "--episodes", 2, "--force")
    assert forced.returncode == 0, forced.stderr
    assert target.read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_a_sonar_mounted_outside_the_robot_is_said(tmp_path: Path) -> None:
    """sonar.mount = [5, 0, 0] on a 0.25 m robot was accepted without a word."""
    config = tmp_path / "far.toml"
    config.write_text("[sonar]\nmount = [5.0, 0.0, 0.0]\n")
    far = run_sonarcal("simulate", "-o", tmp_path / "far.mcap", "--episodes", 2, "--config", config)
    assert far.returncode == 0, far.stderr
    assert (
        "warning: sonar.mount puts the sonar 5 m from the robot's centre, outside its 0.25 m"
        in (far.stderr)
    )
    near = run_sonarcal("simulate", "-o", tmp_path / "near.mcap", "--episodes", 2)
    assert "sonar.mount" not in near.stderr


def test_a_bad_config_names_the_key(tmp_path: Path) -> None:
    config = tmp_path / "sim.toml"
    config.write_text("[sonar]\nmax_rnage = 4.0\n")
    error = assert_clean_error(
        run_sonarcal("simulate", "-o", tmp_path / "x.mcap", "--config", config)
    )
    assert "sonar.max_rnage" in error
    assert "max_range" in error  # the valid keys are listed
    assert not (tmp_path / "x.mcap").exists()


def test_flags_override_the_config(tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    result = run_sonarcal(
        "simulate", "-o", out, "--episodes", 3, "--odom-rate", "2", "--segments", "1", "--json"
    )
    assert result.returncode == 0, result.stderr
    with out.open("rb") as stream:
        record = next(m for m in make_reader(stream).iter_metadata() if m.name == "sonarcal")
    config = json.loads(record.metadata["config"])
    assert config["drive"]["odom_rate_hz"] == 2.0
    assert config["drive"]["segments"] == 1


def test_json_is_the_summary_the_writer_returns(tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    result = run_sonarcal("simulate", "-o", out, "--episodes", 6, "--seed", 2, "--json")
    assert result.returncode == 0, result.stderr
    summary = write_simulation_log(out, default_config(), episodes=6, seed=2, force=True)
    assert isinstance(summary, SimulationSummary)
    assert json.loads(result.stdout) == summary.to_json()
    assert list(summary.to_json()) == [
        "output", "episodes", "worlds", "collisions", "no_echo", "too_close", "segments",
        "odometry_samples", "duration_s", "messages",
    ]  # fmt: skip
