"""Rings of transducers: a RosAria-style ROS 1 bag (PointCloud, PointCloud2, p2os SonarArray) reads
into the same readings and poses as the equivalent ROS 2 log of one Range topic per transducer;
extract labels each transducer's readings in its own frame, as an independent labelling does."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sonarcal.core import se2
from sonarcal.core.grid import Grid
from sonarcal.core.ring import PIONEER3DX_MM_DEG, load_ring
from sonarcal.core.samples import load_samples
from sonarcal.labels.extract import ExtractOptions, extract_samples
from sonarcal.labels.labelling import label_path
from sonarcal.logs.rosio import open_log
from sonarcal.logs.stream import LogStream
from sonarcal.logs.tf import StaticTree
from tests.conftest import assert_clean_error, run_sonarcal
from tests.ring_logs import (
    CONTACT_S,
    FRONT,
    READ_TIMES_S,
    T0,
    range_of,
    write_ring_logs,
    write_rosaria_bag,
)
from tests.test_extract import _pose_at

S = 10**9
RING_TOPICS = ["/RosAria/sonar", "/RosAria/sonar_pointcloud2", "/sonar"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_ring_logs(tmp_path_factory.mktemp("rings"))


def _stream(path: Path, topic: str | list[str], odom: str, ring: str | None = None) -> Any:
    """Every reading (time, range, frame) and odometry pose of a log, with the stream."""
    with open_log(path) as log:
        stream = LogStream(
            log,
            range_topic=topic,
            odom_topic=odom,
            tree=StaticTree(),
            ring=None if ring is None else load_ring(ring),
        )
        rows, poses = [], []
        for window in stream.windows(lambda *_: None):
            mounts = stream.mounts()
            frames = stream.sensors.frames
            r = window.readings
            rows += [
                (t, v, frames[s], tuple(mounts[s]))
                for t, v, s in zip(
                    r.time_ns.tolist(), r.range_m.tolist(), r.sensor.tolist(), strict=True
                )
            ]
            poses.append(window.odometry.pose)
    return rows, np.concatenate(poses), stream


@pytest.mark.parametrize("topic", RING_TOPICS)
def test_a_rosaria_bag_reads_as_the_ros2_ring_log(logs: dict[str, Path], topic: str) -> None:
    want, want_poses, _ = _stream(logs["ros2"], "/sonar/*", "/odom")
    got, got_poses, stream = _stream(logs["bag"], topic, "/RosAria/pose")
    assert len(want) == len(READ_TIMES_S) * FRONT
    assert [(t, f) for t, _, f, _ in got] == [(t, f) for t, _, f, _ in want]
    np.testing.assert_allclose([v for _, v, _, _ in got], [v for _, v, _, _ in want], atol=2e-6)
    np.testing.assert_allclose([m for *_, m in got], [m for *_, m in want], atol=1e-6)
    np.testing.assert_array_equal(got_poses, want_poses)
    assert stream.sensors.frames[:3] == ["sonar_0", "sonar_1", "sonar_2"]
    no_echo = sum(math.isinf(range_of(i, k)) for i in range(FRONT) for k in range(66))
    assert stream.filter.no_echo == no_echo


def test_rear_zeros_and_empty_arrays_are_empty_readings(logs: dict[str, Path]) -> None:
    _, _, cloud = _stream(logs["bag"], "/RosAria/sonar", "/RosAria/pose", ring="pioneer3dx")
    (source,) = cloud.sources.values()
    assert source.empty == {f"sonar_{i}": len(READ_TIMES_S) for i in range(8, 16)}
    assert source.unplaced == {"sonar"}
    _, _, array = _stream(logs["bag"], "/sonar", "/RosAria/pose")
    (source,) = array.sources.values()
    assert source.empty_messages == len(READ_TIMES_S)


def _independent_labels(transducer: int, time_s: float, grid: Grid) -> np.ndarray:
    """Transducer ``transducer``'s labels at ``time_s`` from the script itself: the path to its
    next reading 0.1 s later, or to the contact, in its frame from ARIA's table."""
    ring = load_ring("pioneer3dx")
    end_s = round(time_s + 0.1, 1)
    hit = time_s < CONTACT_S <= end_s
    end_s = CONTACT_S if hit else min(end_s, 7.0)
    times = [time_s, *[t for t in np.arange(0.5, 7.0001, 0.05) if time_s < t < end_s], end_s]
    body = np.array([_pose_at(float(t)) for t in times])
    sensor = se2.compose(body[0], ring.poses[transducer])
    to_sensor = se2.invert(sensor)
    contact = se2.transform_points(body[-1], np.array([0.25, 0.0])) if hit else None
    return label_path(
        se2.transform_points(to_sensor, body[:, :2]),
        None if contact is None else se2.transform_points(to_sensor, contact),
        grid,
    )


@pytest.mark.parametrize(
    ("log", "topics", "odom"),
    [("ros2", ("/sonar/*",), "/odom"), ("bag", ("/RosAria/sonar",), "/RosAria/pose")],
)
def test_extract_labels_each_transducer_as_an_independent_labelling(
    logs: dict[str, Path], log: str, topics: tuple[str, ...], odom: str
) -> None:
    options = ExtractOptions(
        range_topic=topics, odom_topic=odom, contact_topic="/bumper", ring="pioneer3dx"
    )
    result = extract_samples([logs[log]], options)
    samples = result.samples
    assert len(samples) == len(READ_TIMES_S) * FRONT
    assert samples.transducer is not None
    numbers = [samples.transducers[i].number for i in samples.transducer.tolist()]
    assert sorted(set(numbers)) == list(range(FRONT))
    checked = hits = 0
    for k, (stamp, number) in enumerate(zip(samples.stamps.tolist(), numbers, strict=True)):
        time_s = round((round(stamp * 1e9) - T0) / 1e9, 1)
        want = _independent_labels(int(number or 0), time_s, samples.grid)
        np.testing.assert_array_equal(samples.labels[k], want, err_msg=f"{number} at {time_s}")
        checked += 1
        hits += bool((want == 1).any())
    assert checked == len(samples)
    assert hits == FRONT  # every transducer's reading before the bump ends in it
    assert result.summary.transducers == FRONT


def test_extract_of_the_bag_keeps_transducers_in_the_samples_file(
    logs: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "ring.npz"
    result = run_sonarcal(
        "extract",
        logs["bag"],
        "-o",
        out,
        "--range-topic",
        "/RosAria/sonar_pointcloud2",
        "--odom-topic",
        "/RosAria/pose",
        "--contact-topic",
        "/bumper",
        "--ring",
        "pioneer3dx",
    )
    assert result.returncode == 0, result.stderr
    assert "point frame 'sonar'" in result.stderr  # no transform: the body, with a warning
    samples = load_samples(out)
    assert samples.transducer is not None
    assert [t.frame for t in samples.transducers] == [f"sonar_{i}" for i in range(FRONT)]
    np.testing.assert_allclose(samples.transducers[2].mount, [0.148, 0.078, math.radians(30)])
    assert samples.meta["counts"]["empty_readings"] == 8 * len(READ_TIMES_S)
    assert set(samples.meta["counts"]) >= {"transducers", "samples"}


def test_several_range_topics_and_the_front_ring(logs: dict[str, Path]) -> None:
    options = ExtractOptions(
        range_topic=("/sonar/0", "/sonar/3"), odom_topic="/odom", contact_topic="/bumper"
    )
    samples = extract_samples([logs["ros2"]], options).samples
    assert [t.frame for t in samples.transducers] == ["sonar_0", "sonar_3"]
    front = ExtractOptions(
        range_topic="/RosAria/sonar",
        odom_topic="/RosAria/pose",
        contact_topic="/bumper",
        ring="pioneer3dx-front",
    )
    assert len(extract_samples([logs["bag"]], front).samples) == len(READ_TIMES_S) * FRONT


def test_a_ring_log_without_contacts_is_refused(tmp_path: Path) -> None:
    bag = write_rosaria_bag(tmp_path / "nobump.bag", contact=False)
    result = run_sonarcal(
        "extract",
        bag,
        "-o",
        tmp_path / "s.npz",
        "--range-topic",
        "/RosAria/sonar",
        "--odom-topic",
        "/RosAria/pose",
        "--contact-topic",
        "/bumper",
    )
    error = assert_clean_error(result)
    assert "range readings but no contact event on /bumper" in error
    assert not (tmp_path / "s.npz").exists()


def test_a_topic_of_another_type_names_the_range_sources(logs: dict[str, Path]) -> None:
    result = run_sonarcal(
        "extract",
        logs["bag"],
        "-o",
        "unused.npz",
        "--range-topic",
        "/RosAria/bumper_state",
        "--odom-topic",
        "/RosAria/pose",
        "--contact-topic",
        "/bumper",
    )
    error = assert_clean_error(result)
    assert "not a range source" in error
    assert "p2os_msgs/msg/SonarArray" in error


def _pioneer_ring_file(path: Path, front_bumpers_deg: list[float]) -> Path:
    """ARIA's Pioneer 3-DX ring as a ring file, with ``[bumpers]`` placing the front segments."""
    rows = ", ".join(f"[{x / 1000}, {y / 1000}, {h}]" for x, y, h in PIONEER3DX_MM_DEG)
    path.write_text(
        "field_of_view_deg = 30.0\nmin_range = 0.1\nmax_range = 5.0\n"
        f"transducers = [{rows}]\n[bumpers]\nfront_bumpers = {front_bumpers_deg}\n"
    )
    return path


def test_rosaria_bumper_state_is_a_contact_placed_by_the_ring_file(
    logs: dict[str, Path], tmp_path: Path
) -> None:
    """The pressed centre segment at 0° hits the cell the /bumper point (0.25, 0) m hits; placed at
    90° it hits another; without [bumpers] the bump lies in the direction of motion (ahead)."""

    def labels(contact: str, ring: str) -> np.ndarray:
        options = ExtractOptions(
            range_topic="/RosAria/sonar",
            odom_topic="/RosAria/pose",
            contact_topic=contact,
            ring=ring,
        )
        return extract_samples([logs["bag"]], options).samples.labels

    ahead = _pioneer_ring_file(tmp_path / "ahead.toml", [60.0, 30.0, 0.0, -30.0, -60.0])
    left = _pioneer_ring_file(tmp_path / "left.toml", [60.0, 30.0, 90.0, -30.0, -60.0])
    by_point = labels("/bumper", str(ahead))
    assert (by_point == 1).sum() > 0
    np.testing.assert_array_equal(labels("/RosAria/bumper_state", str(ahead)), by_point)
    np.testing.assert_array_equal(labels("/RosAria/bumper_state", "pioneer3dx"), by_point)
    to_the_left = labels("/RosAria/bumper_state", str(left))
    assert to_the_left.shape == by_point.shape
    assert not np.array_equal(to_the_left == 1, by_point == 1)
