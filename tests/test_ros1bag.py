"""ROS 1 bags (format 2.0) read like ROS 2 logs: written with rosbags' own ROS 1 writer from a
simulated ROS 2 log, they give the same readings, poses and samples; cut short, they give what
their complete chunks hold."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from sonarcal.logs.rosio import open_log
from sonarcal.logs.rosio.cdr.schemas import typestore_from_schema
from sonarcal.logs.simlog import write_simulation_log
from sonarcal.sim.config import default_config, with_overrides
from tests.conftest import assert_clean_error, run_sonarcal

NOETIC = get_typestore(Stores.ROS1_NOETIC)
NOETIC.register(  # tf2_msgs is not among rosbags' Noetic types
    get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
)
BUMPER_TYPE = "rosaria_phi/msg/BumperState"
BUMPER_DEF = "std_msgs/Header header\nbool[] front_bumpers\nbool[] rear_bumpers\n"
BUMPER_DEF += "=" * 80 + "\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n"


def _as_ros1(value: Any, cls: Any) -> Any:
    """A ROS 2 message object as the ROS 1 class ``cls`` (same field names; ``seq`` = 0)."""
    kwargs = {}
    for name in cls.__dataclass_fields__:
        if not hasattr(value, name):
            kwargs[name] = 0  # Header.seq
            continue
        item = getattr(value, name)
        if hasattr(item, "__dataclass_fields__"):
            kwargs[name] = _as_ros1(item, NOETIC.types[_msgtype(item)])
        elif isinstance(item, list):
            kwargs[name] = [_as_ros1(x, NOETIC.types[_msgtype(x)]) for x in item]
        else:
            kwargs[name] = item
    return cls(**kwargs)


def _msgtype(message: Any) -> str:
    return str(message.__msgtype__)


def write_ros1_copy(mcap: Path, bag: Path, *, compression: str = "lz4", chunk: int = 64_000) -> int:
    """The messages of a ROS 2 MCAP log as a ROS 1 bag (Noetic definitions), plus a custom-typed
    bumper topic whose definition lives only in the bag; the number of messages written."""
    writer = Writer(bag)
    if compression != "none":
        writer.set_compression(Writer.CompressionFormat[compression.upper()])
    writer.chunk_threshold = chunk
    written = 0
    with writer, mcap.open("rb") as stream:
        connections: dict[str, Any] = {}
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            assert schema is not None
            store = typestore_from_schema(schema.name, schema.encoding, schema.data.decode())
            ros2 = store.deserialize_cdr(message.data, schema.name)
            if channel.topic not in connections:
                connections[channel.topic] = writer.add_connection(
                    channel.topic, schema.name, typestore=NOETIC
                )
            ros1 = _as_ros1(ros2, NOETIC.types[schema.name])
            writer.write(
                connections[channel.topic],
                message.log_time,
                bytes(NOETIC.serialize_ros1(ros1, schema.name)),
            )
            written += 1
        custom = get_typestore(Stores.EMPTY)
        custom.register(get_types_from_msg(BUMPER_DEF, BUMPER_TYPE))
        bumper = writer.add_connection(
            "/RosAria/bumper_state", BUMPER_TYPE, msgdef=BUMPER_DEF, md5sum="0" * 32
        )
        header = custom.types["std_msgs/msg/Header"](
            seq=0, stamp=custom.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id=""
        )
        state = custom.types[BUMPER_TYPE](
            header=header,
            front_bumpers=np.array([False, True, False, False, False]),
            rear_bumpers=np.zeros(5, dtype=bool),
        )
        writer.write(bumper, 10**9, bytes(custom.serialize_ros1(state, BUMPER_TYPE)))
    return written + 1


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("ros1")
    mcap = folder / "sim.mcap"
    cfg = with_overrides(default_config(), **{"world.world_every": 30})
    write_simulation_log(mcap, cfg, episodes=60, seed=3)
    bag = folder / "sim.bag"
    write_ros1_copy(mcap, bag)
    return {"mcap": mcap, "bag": bag, "folder": folder}


def _all_payload_fields(path: Path, topic: str, fields: list[str]) -> dict[str, np.ndarray]:
    from sonarcal.logs.rosio import decode_fields

    with open_log(path) as log:
        store = log.typestore_for(topic)
        parts = [
            decode_fields(batch, store, fields)
            for w in log.iter_windows([topic])
            for batch in w.values()
        ]
    return {f: np.concatenate([p[f] for p in parts]) for f in fields}


def test_a_bag_has_the_logs_topics_counts_and_times(logs: dict[str, Path]) -> None:
    with open_log(logs["mcap"]) as ros2, open_log(logs["bag"]) as ros1:
        want = {t: (i.msgtype, i.count) for t, i in ros2.topics().items()}
        got = {t: (i.msgtype, i.count) for t, i in ros1.topics().items()}
        assert got == {**want, "/RosAria/bumper_state": (BUMPER_TYPE, 1)}
        assert ros1.time_range() is not None
        assert ros1.time_range()[0] == min(ros2.time_range()[0], 10**9)  # type: ignore[index]
        assert not ros1.damage


@pytest.mark.parametrize(
    ("topic", "fields"),
    [
        ("/sonar/range", ["range", "field_of_view", "header.stamp.sec", "header.stamp.nanosec"]),
        ("/odom", ["pose.pose.position.x", "pose.pose.position.y", "pose.pose.orientation.z"]),
    ],
)
def test_a_bags_messages_decode_to_the_same_values(
    logs: dict[str, Path], topic: str, fields: list[str]
) -> None:
    want = _all_payload_fields(logs["mcap"], topic, fields)
    got = _all_payload_fields(logs["bag"], topic, fields)
    for field in fields:
        np.testing.assert_array_equal(got[field], want[field], err_msg=field)


def test_a_custom_type_decodes_with_the_definition_in_the_bag(logs: dict[str, Path]) -> None:
    with open_log(logs["bag"]) as log:
        decode = log.decoder("/RosAria/bumper_state")
        (window,) = list(log.iter_windows(["/RosAria/bumper_state"]))
        message = decode(window["/RosAria/bumper_state"].payload(0))
    assert message.front_bumpers.tolist() == [False, True, False, False, False]
    assert message.header.seq == 0


def test_extract_gives_the_same_samples_from_the_bag(logs: dict[str, Path]) -> None:
    folder = logs["folder"]
    for name in ("mcap", "bag"):
        result = run_sonarcal("extract", logs[name], "-o", folder / f"{name}.npz")
        assert result.returncode == 0, result.stderr
    with np.load(folder / "mcap.npz") as a, np.load(folder / "bag.npz") as b:
        np.testing.assert_array_equal(a["labels"], b["labels"])
        np.testing.assert_array_equal(a["ranges"], b["ranges"])
        assert a["labels"].shape[0] == 60
    info = run_sonarcal("info", logs["bag"])
    assert info.returncode == 0, info.stderr
    assert "rosaria_phi/msg/BumperState" in info.stdout


@pytest.mark.parametrize("compression", ["none", "bz2"])
def test_uncompressed_and_bz2_bags_read_alike(
    logs: dict[str, Path], tmp_path: Path, compression: str
) -> None:
    bag = tmp_path / f"{compression}.bag"
    write_ros1_copy(logs["mcap"], bag, compression=compression)
    fields = ["range"]
    np.testing.assert_array_equal(
        _all_payload_fields(bag, "/sonar/range", fields)["range"],
        _all_payload_fields(logs["mcap"], "/sonar/range", fields)["range"],
    )


def test_a_bag_cut_short_yields_its_complete_chunks_with_a_warning(
    logs: dict[str, Path], tmp_path: Path
) -> None:
    data = logs["bag"].read_bytes()
    cut = tmp_path / "killed.bag"
    cut.write_bytes(data[: int(len(data) * 0.6)])  # the index and the last chunks are gone
    with open_log(cut) as log:
        counts = {t: i.count for t, i in log.topics().items()}
        damage = log.damage
    with open_log(logs["bag"]) as log:
        full = {t: i.count for t, i in log.topics().items()}
    assert 0 < counts["/odom"] < full["/odom"]
    assert damage.data_lost
    assert any("has no readable index" in n for n in damage.notes), damage.notes
    assert any("inside a chunk" in n for n in damage.notes), damage.notes

    result = run_sonarcal("extract", cut, "-o", tmp_path / "part.npz")
    assert result.returncode == 0, result.stderr
    assert "warning:" in result.stderr
    with np.load(tmp_path / "part.npz") as part:
        assert 0 < part["labels"].shape[0] < 60
    strict = run_sonarcal("extract", cut, "-o", tmp_path / "strict.npz", "--strict")
    assert_clean_error(strict)
    assert not (tmp_path / "strict.npz").exists()


@pytest.mark.parametrize("copies", ["the index's", "every"])
def test_a_connection_record_whose_definition_does_not_parse(
    logs: dict[str, Path], tmp_path: Path, copies: str
) -> None:
    """The index's copy damaged: the chunk's copy is read instead, every count kept. Every copy:
    an incomplete definition (other writers store them) stays, not called damage; only decoding
    that topic fails, with a readable message."""
    bag = tmp_path / "plain.bag"
    write_ros1_copy(logs["mcap"], bag, compression="none")  # the definitions are plain text
    data = bag.read_bytes()
    definition = (
        b"message_definition=std_msgs/Header header\ngeometry_msgs/Pose pose"  # PoseStamped
    )
    found = [i for i in range(len(data)) if data.startswith(definition, i)]
    assert len(found) >= 2  # in a chunk, and in the index at the end
    damaged = bytearray(data)
    for start in found if copies == "every" else found[-1:]:
        end = start + len(definition)
        damaged[end - 4 : end] = b")(*&"  # the field name of its pose
    broken = tmp_path / "broken.bag"
    broken.write_bytes(bytes(damaged))
    with open_log(bag) as log:
        full = {t: i.count for t, i in log.topics().items()}
    with open_log(broken) as log:
        counts = {t: i.count for t, i in log.topics().items()}
        damage = log.damage
    assert counts == full
    assert not damage.data_lost
    chunk_copy = (
        "the index's record of the connection of /ground_truth/pose is damaged: its definition "
        "was read from the chunk instead"
    )
    assert (chunk_copy in " ".join(damage.notes)) == (copies != "every")
    result = run_sonarcal("extract", broken, "-o", tmp_path / "s.npz", "--strict")
    assert result.returncode == 0, result.stderr  # extract does not read /ground_truth/pose
    world = run_sonarcal("plot", "--log", broken, "-o", tmp_path / "w.png")
    if copies == "every":
        error = assert_clean_error(world)
        assert "/ground_truth/pose does not match the definition stored in the bag" in error
        assert error.isprintable()
        assert len(error) < 400
    else:
        assert world.returncode == 0, world.stderr


def test_a_connection_record_with_a_damaged_field_is_skipped_not_a_traceback(
    logs: dict[str, Path], tmp_path: Path
) -> None:
    bag = tmp_path / "plain.bag"
    write_ros1_copy(logs["mcap"], bag, compression="none")
    data = bag.read_bytes()
    key = b"type=geometry_msgs/PoseStamped"
    last = data.rindex(key)  # the index's copy of /ground_truth/pose's connection record
    broken = tmp_path / "broken.bag"
    broken.write_bytes(data[:last] + b"tXpe" + data[last + 4 :])
    result = run_sonarcal("info", broken)
    assert result.returncode == 0, result.stderr
    with open_log(bag) as log:
        full = {t: i.count for t, i in log.topics().items()}
    with open_log(broken) as log:
        assert {t: i.count for t, i in log.topics().items()} == full
