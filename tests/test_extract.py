"""`sonarcal extract` on logs written by other tools, checked cell by cell, and on damaged logs."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Writer as BagWriter
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.typesys import Stores

from sonarcal.core.grid import Grid
from sonarcal.core.samples import load_samples
from sonarcal.labels.extract import Dropped, ExtractOptions, extract_samples
from tests.conftest import assert_clean_error, run_sonarcal
from tests.robot_msgs import robot_typestore

S = 10**9
T0 = 1_700_000_000 * S
FREE_1 = {(8, c) for c in range(7, 12)}  # body x 0 → 1.0 m, sensor 0.15 m ahead: x −0.15 → 0.85
HIT_1 = {(8, 12)}  # contact 0.25 m ahead of the centre at x = 1.0: sensor x = 1.1
FREE_2 = {(8, 7), (8, 8), (8, 9)}  # turned left, then 0.5 m along the sensor's x from −0.15


def _header(t: Any, time_ns: int, frame: str) -> Any:
    stamp = t["builtin_interfaces/msg/Time"](sec=time_ns // S, nanosec=time_ns % S)
    return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def _pose_at(time_s: float) -> tuple[float, float, float]:
    """The scripted robot: drive 1 m forward (1.5–3.5 s), bump, turn left (4–4.5 s), drive 0.5 m."""
    if time_s < 1.5:
        return 0.0, 0.0, 0.0
    if time_s < 3.5:
        return 0.5 * (time_s - 1.5), 0.0, 0.0
    if time_s < 4.0:
        return 1.0, 0.0, 0.0
    if time_s < 4.5:
        return 1.0, 0.0, math.pi * (time_s - 4.0)
    if time_s < 5.5:
        return 1.0, 0.0, math.pi / 2
    return 1.0, min(0.5 * (time_s - 5.5), 0.5), math.pi / 2


def _contact_messages(t: Any, kind: str) -> list[tuple[int, Any]]:
    """Bumper messages of ``kind`` around the one collision at 3.5 s."""
    at = T0 + int(3.5 * S)
    if kind == "geometry_msgs/msg/PointStamped":
        point = t["geometry_msgs/msg/Point"](x=0.25, y=0.0, z=0.0)
        return [(at, t[kind](header=_header(t, at, "base_link"), point=point))]
    if kind == "std_msgs/msg/Bool":
        return [
            (T0 + int(s * S), t[kind](data=T0 + int(s * S) in (at, at + S // 20)))
            for s in np.arange(0.5, 6.0, 0.05)
        ]
    if kind == "irobot_create_msgs/msg/HazardDetectionVector":
        hazard = t["irobot_create_msgs/msg/HazardDetection"]

        def vector(time_ns: int, bumps: int) -> Any:
            found = [hazard(header=_header(t, time_ns, "bump_front_center"), type=1)] * bumps
            return t[kind](header=_header(t, time_ns, "base_link"), detections=found)

        return [
            (at - S // 10, vector(at - S // 10, 0)),
            (at, vector(at, 1)),
            (at + S // 10, vector(at + S // 10, 1)),
        ]
    if kind == "kobuki_ros_interfaces/msg/BumperEvent":
        return [(at, t[kind](bumper=1, state=1)), (at + S // 2, t[kind](bumper=1, state=0))]
    if kind == "gazebo_msgs/msg/ContactsState":
        v3 = t["geometry_msgs/msg/Vector3"]
        zero = t["geometry_msgs/msg/Wrench"](
            force=v3(x=0.0, y=0.0, z=0.0), torque=v3(x=0.0, y=0.0, z=0.0)
        )
        state = t["gazebo_msgs/msg/ContactState"](
            info="",
            collision1_name="robot",
            collision2_name="wall",
            wrenches=[],
            total_wrench=zero,
            contact_positions=[v3(x=0.25, y=0.0, z=0.0)],
            contact_normals=[],
            depths=np.zeros(0),
        )
        return [
            (at - S // 10, t[kind](header=_header(t, at, "base_link"), states=[])),
            (at, t[kind](header=_header(t, at, "base_link"), states=[state])),
        ]
    raise AssertionError(kind)


def write_robot_bag(
    folder: Path,
    *,
    contact_type: str = "geometry_msgs/msg/PointStamped",
    store: Stores = Stores.ROS2_JAZZY,
    storage: StoragePlugin = StoragePlugin.MCAP,
    topics: tuple[str, str, str] = ("/robot/sonar_front", "/wheel_odom", "/bumper"),
    edit: Callable[[list[tuple[str, str, int, Any]], Any], list[tuple[str, str, int, Any]]]
    | None = None,
) -> Path:
    """A rosbag2 folder written by rosbags' Writer: a scripted drive with one collision.

    ``edit(messages, types)`` may change the (topic, type, log time, message) list before writing.
    """
    typestore = robot_typestore(store)
    t = typestore.types
    range_topic, odom_topic, contact_topic = topics
    messages: list[tuple[str, str, int, Any]] = []

    def transform(parent: str, child: str, x: float) -> Any:
        v3, q = t["geometry_msgs/msg/Vector3"], t["geometry_msgs/msg/Quaternion"]
        return t["geometry_msgs/msg/TransformStamped"](
            header=_header(t, T0, parent),
            child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=v3(x=x, y=0.0, z=0.3), rotation=q(x=0.0, y=0.0, z=0.0, w=1.0)
            ),
        )

    tf = t["tf2_msgs/msg/TFMessage"](
        transforms=[
            transform("base_link", "sonar_mount", 0.1),
            transform("sonar_mount", "sonar_front", 0.05),
        ]
    )
    messages.append(("/tf_static", "tf2_msgs/msg/TFMessage", T0, tf))
    for time_s in np.arange(0.5, 7.0001, 0.05):
        time_ns = T0 + round(time_s * S)
        x, y, yaw = _pose_at(float(time_s))
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
            ),
        )
        v3 = t["geometry_msgs/msg/Vector3"]
        twist = t["geometry_msgs/msg/Twist"](
            linear=v3(x=0.0, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=0.0)
        )
        odom = t["nav_msgs/msg/Odometry"](
            header=_header(t, time_ns, "odom"),
            child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )
        messages.append((odom_topic, "nav_msgs/msg/Odometry", time_ns, odom))
    has_variance = "variance" in dict(typestore.fielddefs["sensor_msgs/msg/Range"][1])
    for time_s, value in ((1.0, 1.2), (5.0, math.inf), (5.2, math.nan), (5.3, 9.0)):
        time_ns = T0 + int(time_s * S)
        fields = {
            "header": _header(t, time_ns, "sonar_front"),
            "radiation_type": 0,
            "field_of_view": 0.5,
            "min_range": 0.15,
            "max_range": 5.0,
            "range": value,
        }
        if has_variance:
            fields["variance"] = 0.0
        messages.append(
            (range_topic, "sensor_msgs/msg/Range", time_ns, t["sensor_msgs/msg/Range"](**fields))
        )
    messages += [
        (contact_topic, contact_type, time_ns, msg)
        for time_ns, msg in _contact_messages(t, contact_type)
    ]
    messages.sort(key=lambda m: m[2])
    if edit is not None:
        messages = edit(messages, t)
    with BagWriter(folder, version=9, storage_plugin=storage) as writer:
        connections: dict[str, Any] = {}
        for topic, msgtype, time_ns, msg in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=typestore)
            writer.write(connections[topic], time_ns, typestore.serialize_cdr(msg, msgtype))
    return folder


def _options(**kw: Any) -> ExtractOptions:
    return ExtractOptions(
        range_topic="/robot/sonar_front", odom_topic="/wheel_odom", contact_topic="/bumper", **kw
    )


def _cells(labels: np.ndarray, value: int) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in np.argwhere(labels == value)}


CONTACT_TYPES = [
    "geometry_msgs/msg/PointStamped",
    "std_msgs/msg/Bool",
    "irobot_create_msgs/msg/HazardDetectionVector",
    "kobuki_ros_interfaces/msg/BumperEvent",
    "gazebo_msgs/msg/ContactsState",
]


@pytest.mark.parametrize("contact_type", CONTACT_TYPES)
def test_each_contact_type_gives_the_hand_computed_labels(
    tmp_path: Path, contact_type: str
) -> None:
    bag = write_robot_bag(tmp_path / "bag", contact_type=contact_type)
    result = extract_samples([bag], _options())
    samples = result.samples
    assert samples.ranges.tolist() == [pytest.approx(1.2), np.inf]
    assert _cells(samples.labels[0], 0) == FREE_1
    assert _cells(samples.labels[0], 1) == HIT_1
    assert _cells(samples.labels[1], 0) == FREE_2
    assert _cells(samples.labels[1], 1) == set()
    assert result.summary.dropped == Dropped(nan=1, out_of_limits=1, no_odometry=0, out_of_order=0)
    assert result.warnings == []


@pytest.mark.parametrize(
    ("store", "storage"),
    [
        (Stores.ROS2_HUMBLE, StoragePlugin.MCAP),
        (Stores.ROS2_HUMBLE, StoragePlugin.SQLITE3),
        (Stores.ROS2_JAZZY, StoragePlugin.SQLITE3),
    ],
)
def test_humble_jazzy_mcap_and_db3_bags_agree(
    tmp_path: Path, store: Stores, storage: StoragePlugin
) -> None:
    bag = write_robot_bag(tmp_path / "bag", store=store, storage=storage)
    samples = extract_samples([bag], _options()).samples
    assert _cells(samples.labels[0], 1) == HIT_1
    assert _cells(samples.labels[1], 0) == FREE_2


def test_body_footprint_and_another_grid(tmp_path: Path) -> None:
    bag = write_robot_bag(tmp_path / "bag")
    samples = extract_samples([bag], _options(footprint="body", grid=Grid(8, 0.5))).samples
    assert samples.labels.shape == (2, 8, 8)
    # a 0.25 m disc along y = 0: rows 3 and 4 of 0.5 m cells (y in (−0.25, 0.25))
    assert {r for r, _ in _cells(samples.labels[0], 0)} == {3, 4}
    assert _cells(samples.labels[0], 1) == {(4, 6)}  # x = 1.1 m


def test_max_is_no_echo_and_several_inputs_append(tmp_path: Path) -> None:
    bag = write_robot_bag(tmp_path / "bag")
    result = extract_samples([bag, bag], _options())
    assert len(result.samples) == 4
    np.testing.assert_array_equal(result.samples.labels[:2], result.samples.labels[2:])


def test_a_missing_topic_lists_what_the_log_has(tmp_path: Path) -> None:
    bag = write_robot_bag(tmp_path / "bag")
    result = run_sonarcal("extract", bag, "-o", tmp_path / "s.npz")  # default topics are absent
    error = assert_clean_error(result)
    assert "/sonar/range" in error
    assert "/robot/sonar_front" in error  # the topics it has are listed
    assert "sensor_msgs/msg/Range" in error
    assert not (tmp_path / "s.npz").exists()


def test_an_unsupported_contact_type_names_the_supported_ones(tmp_path: Path) -> None:
    bag = write_robot_bag(tmp_path / "bag")
    result = run_sonarcal(
        "extract",
        bag,
        "-o",
        tmp_path / "s.npz",
        "--range-topic",
        "/robot/sonar_front",
        "--odom-topic",
        "/wheel_odom",
        "--contact-topic",
        "/wheel_odom",
    )
    error = assert_clean_error(result)
    assert "nav_msgs/msg/Odometry" in error
    assert "kobuki_ros_interfaces/msg/BumperEvent" in error


# --- simulated logs: round trip, damage -------------------------------------------------------


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("simlog")
    config = folder / "exact.toml"
    config.write_text(
        "[odometry]\ndistance_scale_error = 0.0\nrotation_scale_error = 0.0\n"
        "curvature_error = 0.0\ndistance_noise = 0.0\nrotation_noise = 0.0\ndrive_yaw_noise = 0.0\n"
    )
    log = folder / "sim.mcap"
    result = run_sonarcal("simulate", "-o", log, "--episodes", 150, "--seed", 5, "--config", config)
    assert result.returncode == 0, result.stderr
    return log


@pytest.fixture(scope="module")
def sim_samples(sim_log: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("simsamples") / "samples.npz"
    result = run_sonarcal("extract", sim_log, "-o", out, "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["samples"] == 150
    assert result.stderr.strip() == ""  # no warnings for an intact simulated log
    return out


def test_simulated_hits_match_the_ground_truth_contact(sim_log: Path, sim_samples: Path) -> None:
    samples = load_samples(sim_samples)
    truth: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([sim_log]) as reader:
        for connection, time_ns, raw in reader.messages():
            if connection.topic in ("/ground_truth/pose", "/bumper/contact", "/sonar/range"):
                truth.setdefault(connection.topic, []).append(
                    (time_ns, reader.deserialize(raw, connection.msgtype))
                )
    poses = {time_ns: msg.pose for time_ns, msg in truth["/ground_truth/pose"]}
    reading_times = [time_ns for time_ns, _ in truth["/sonar/range"]]
    checked = 0
    for time_ns, contact in truth["/bumper/contact"]:
        index = int(np.searchsorted(reading_times, time_ns)) - 1
        reading_pose, contact_pose = poses[reading_times[index]], poses[time_ns]
        yaw = lambda p: 2 * math.atan2(p.orientation.z, p.orientation.w)  # noqa: E731
        c, s = math.cos(yaw(contact_pose)), math.sin(yaw(contact_pose))
        world = np.array(
            [
                contact_pose.position.x + c * contact.point.x - s * contact.point.y,
                contact_pose.position.y + s * contact.point.x + c * contact.point.y,
            ]
        )
        rel = world - [reading_pose.position.x, reading_pose.position.y]
        c, s = math.cos(yaw(reading_pose)), math.sin(yaw(reading_pose))
        local = np.array(
            [c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]]
        )  # the sonar sits at the centre
        row, col, inside = samples.grid.cell_index(local)
        hits = np.argwhere(samples.labels[index] == 1).tolist()
        if (
            inside
            and min(abs((local[k] + 2.0) / 0.25 - round((local[k] + 2.0) / 0.25)) for k in (0, 1))
            > 1e-6
        ):
            assert hits == [[int(row), int(col)]]
            checked += 1
        elif not inside:
            assert hits == []
    assert checked > 50


def _chunks(path: Path) -> list[Any]:
    with path.open("rb") as stream:
        return sorted(
            make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset
        )


@pytest.mark.parametrize("fraction", [0.3, 0.55, 0.8])
def test_a_truncated_log_keeps_every_complete_sample(
    sim_log: Path, sim_samples: Path, tmp_path: Path, fraction: float
) -> None:
    intact = load_samples(sim_samples)
    chunks = _chunks(sim_log)
    cut_chunk = chunks[int(len(chunks) * fraction)]
    cut = cut_chunk.chunk_start_offset + cut_chunk.chunk_length // 2
    damaged = tmp_path / "cut.mcap"
    damaged.write_bytes(sim_log.read_bytes()[:cut])
    out = tmp_path / "s.npz"
    result = run_sonarcal("extract", damaged, "-o", out)
    assert result.returncode == 0, result.stderr
    assert "damaged input: 1 chunk(s)" in result.stderr
    got = load_samples(out)
    # exactly the readings of the complete chunks; all but the last identical to the intact log's
    expected = int(np.count_nonzero(intact.stamps * 1e9 < cut_chunk.message_start_time))
    assert len(got) == expected
    np.testing.assert_array_equal(got.labels[:-1], intact.labels[: expected - 1])
    np.testing.assert_array_equal(got.ranges, intact.ranges[:expected])
    strict = run_sonarcal("extract", damaged, "-o", tmp_path / "strict.npz", "--strict")
    assert "--strict" in assert_clean_error(strict)
    assert not (tmp_path / "strict.npz").exists()


def test_a_corrupt_chunk_loses_only_its_own_samples(
    sim_log: Path, sim_samples: Path, tmp_path: Path
) -> None:
    intact = load_samples(sim_samples)
    chunks = _chunks(sim_log)
    bad = chunks[len(chunks) // 2]
    data = bytearray(sim_log.read_bytes())
    data[bad.chunk_start_offset + bad.chunk_length - 40] ^= 0xFF  # inside the compressed records
    damaged = tmp_path / "flipped.mcap"
    damaged.write_bytes(bytes(data))
    result = extract_samples([damaged], ExtractOptions())
    assert result.summary.damage.chunks_lost == 1
    assert any("1 chunk(s)" in w for w in result.warnings)
    stamps_ns = intact.stamps * 1e9
    in_bad = (stamps_ns >= bad.message_start_time) & (stamps_ns <= bad.message_end_time)
    assert len(result.samples) == len(intact) - int(np.count_nonzero(in_bad))
    before = int(np.count_nonzero(stamps_ns < bad.message_start_time))
    np.testing.assert_array_equal(result.samples.labels[: before - 1], intact.labels[: before - 1])
    np.testing.assert_array_equal(result.samples.ranges, intact.ranges[~in_bad])
