"""``info`` lists a log's transducers: frame, pose and what placed it, rate, no-echo share, empty
readings, for Range topics, PointCloud and PointCloud2 rings and p2os SonarArrays alike."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sonarcal.core.ring import pioneer3dx
from sonarcal.models.modelfile import load_model
from sonarcal.report.info import LogDescription, describe
from tests.conftest import assert_clean_error, run_sonarcal
from tests.ring_logs import FRONT, READ_TIMES_S, range_of, write_ring_logs

STEPS = len(READ_TIMES_S)


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_ring_logs(tmp_path_factory.mktemp("ringinfo"))


def _no_echo_share(transducer: int) -> float:
    return float(np.mean([range_of(transducer, k) == np.inf for k in range(STEPS)]))


def _by_topic(info: dict[str, object], topic: str) -> list[dict[str, object]]:
    return [t for t in info["transducers"] if t["topic"] == topic]  # type: ignore[attr-defined]


def test_info_json_lists_the_rosaria_rings_transducers(
    logs: dict[str, Path], tmp_path: Path
) -> None:
    result = run_sonarcal("info", logs["bag"], "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    poses = pioneer3dx().poses
    for topic in ("/RosAria/sonar", "/RosAria/sonar_pointcloud2", "/sonar"):
        entries = _by_topic(info, topic)
        fitted = entries[:FRONT]
        assert [t["frame_id"] for t in entries] == [
            f"sonar_{i}" for i in range(16 if topic.startswith("/RosAria") else FRONT)
        ]
        for i, t in enumerate(fitted):
            pose = t["pose"]
            np.testing.assert_allclose([pose["x"], pose["y"], pose["heading"]], poses[i])
            assert t["pose_from"] == "ring pioneer3dx"
            assert (t["readings"], t["rate_hz"], t["empty_readings"]) == (STEPS, 10.0, 0)
            assert t["no_echo_share"] == pytest.approx(_no_echo_share(i))
        for t in entries[FRONT:]:  # the rear 8 of a cloud: (0, 0, 0) every time
            assert (t["readings"], t["rate_hz"], t["empty_readings"]) == (0, None, STEPS)
    assert info["empty_ring_messages"] == {"/sonar": STEPS}  # p2os between cycles
    # one ring on three topics: the command reads it once (each topic again would count twice)
    assert "--range-topic /RosAria/sonar --odom-topic" in info["extract_command"]
    both = run_sonarcal(
        "extract", logs["bag"], "-o", tmp_path / "twice.npz", "--range-topic", "/RosAria/sonar",
        "--range-topic", "/RosAria/sonar_pointcloud2", "--odom-topic", "/RosAria/pose",
        "--contact-topic", "/RosAria/bumper_state",
    )  # fmt: skip
    assert both.returncode == 0, both.stderr
    assert (
        "/RosAria/sonar, /RosAria/sonar_pointcloud2 give the same transducer frames (sonar_0, "
        "sonar_1, sonar_2 and 5 more)"
    ) in both.stderr


def test_transforms_place_the_ros2_rings_transducers(logs: dict[str, Path]) -> None:
    info = describe(logs["ros2"])
    assert isinstance(info, LogDescription)
    entries = info.transducers
    assert [t.topic for t in entries] == [f"/sonar/{i}" for i in range(FRONT)]
    assert {t.pose_from for t in entries} == {"tf"}
    np.testing.assert_allclose(
        [[t.pose.x, t.pose.y, t.pose.heading] for t in entries],
        pioneer3dx().poses[:FRONT],
        atol=1e-12,
    )
    assert entries[7].no_echo_share == 1.0


def test_the_table_and_another_ring(logs: dict[str, Path], tmp_path: Path) -> None:
    result = run_sonarcal("info", logs["bag"], "--ring", "pioneer3dx-front")
    assert result.returncode == 0, result.stderr
    table = result.stdout[result.stdout.index("transducers") :]
    assert "ring pioneer3dx-front" in table
    assert "sonar_8" not in table  # the front ring has transducers 0–7 only
    assert "/sonar: 66 message(s) without ranges" in result.stdout
    row = next(line for line in table.splitlines() if "sonar_2 " in line)
    assert "0.148, 0.078" in row
    assert "│          30 │" in row
    assert result.stdout.rstrip().endswith("--ring pioneer3dx-front")  # extract reads it so
    error = assert_clean_error(run_sonarcal("info", logs["bag"], "--ring", tmp_path / "no.toml"))
    assert "no.toml cannot be read" in error


def test_a_model_names_the_transducers_it_serves_from_samples_and_statistics(
    tmp_path: Path,
) -> None:
    """A ring's samples and its statistics both give a model file naming the ring's transducers;
    info prints them."""
    log = tmp_path / "ring.mcap"
    made = run_sonarcal("simulate", "-o", log, "--episodes", 20, "--ring", "pioneer3dx-front")
    assert made.returncode == 0, made.stderr
    frames = [f"sonar_{i}" for i in range(8)]
    for flags, name in (((), "samples"), (("--stats",), "stats")):
        data, model = tmp_path / f"{name}.npz", tmp_path / f"{name}-model.npz"
        extracted = run_sonarcal("extract", log, "-o", data, "--range-topic", "/sonar/*", *flags)
        assert extracted.returncode == 0, extracted.stderr
        trained = run_sonarcal("train", data, "-o", model)
        assert trained.returncode == 0, trained.stderr
        served = load_model(model).meta["transducers"]
        assert [t["frame"] for t in served] == frames
        assert served[2]["mount"] == pytest.approx([0.148, 0.078, math.radians(30)])
        shown = run_sonarcal("info", model)
        assert "8 transducers, pooled: sonar_0" in shown.stdout
