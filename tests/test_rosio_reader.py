"""Reading whole logs back: every message with its topic, time and values; formats; clear errors."""

from __future__ import annotations

import itertools
import sqlite3
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer
from rosbags.typesys import Stores, get_types_from_idl, get_typestore

from sonarcal.errors import LogError
from sonarcal.logs.rosio import decode_fields, open_log, require_topics, topic_names
from sonarcal.logs.rosio.mcap.channels import summary_topics

from .test_rosio_support import (
    HUMBLE,
    JAZZY,
    ODOM,
    RANGE,
    Msg,
    range_msg,
    read_all,
    robot_messages,
    write_bag,
    write_mcap,
    write_split_bag,
)

TOPICS = ["/bumper/contact", "/odom", "/sonar/range", "/tf", "/tf_static"]


def expected(messages: list[Msg], store, topics=None) -> Counter:  # type: ignore[no-untyped-def]
    return Counter(
        (m.topic, m.log_time, bytes(store.serialize_cdr(m.obj, m.msgtype)))
        for m in messages
        if topics is None or m.topic in topics
    )


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_every_message_comes_back_with_topic_time_and_bytes(
    tmp_path: Path, compression: str
) -> None:
    messages = robot_messages(JAZZY, readings=40)
    path = write_mcap(tmp_path / "log.mcap", messages, JAZZY, compression=compression)
    got = read_all(path)
    assert Counter(got) == expected(messages, JAZZY)
    with open_log(path) as log:
        assert not log.damage
        assert log.late_messages == 0
        assert log.time_range() == (
            min(m.log_time for m in messages),
            max(m.log_time for m in messages),
        )
        counts = {t: i.count for t, i in log.topics().items()}
        assert counts == dict(Counter(m.topic for m in messages))
        assert log.topics()["/odom"].msgtype == ODOM
        assert log.topics()["/odom"].schema_encoding == "ros2msg"


def test_each_topic_comes_out_in_log_time_order_with_only_wanted_topics(tmp_path: Path) -> None:
    path = write_mcap(tmp_path / "log.mcap", robot_messages(JAZZY, readings=40), JAZZY)
    with open_log(path) as log:
        last: dict[str, int] = {}
        seen = set()
        for window in log.iter_windows(["/odom", "/sonar/range"]):
            for topic, batch in window.items():
                seen.add(topic)
                assert np.all(np.diff(batch.log_time) >= 0)
                assert batch.log_time[0] >= last.get(topic, 0)
                last[topic] = int(batch.log_time[-1])
        assert seen == {"/odom", "/sonar/range"}


def test_compact_batch_keeps_only_its_payloads(tmp_path: Path) -> None:
    path = write_mcap(tmp_path / "log.mcap", robot_messages(JAZZY, readings=20), JAZZY)
    with open_log(path) as log:
        batch = next(iter(log.iter_windows(["/sonar/range", "/odom"])))["/sonar/range"]
        small = batch.compact()
    assert small.payloads() == batch.payloads()
    assert len(small.buffer) == int(batch.lengths.sum()) < len(batch.buffer)
    assert small.log_time.tolist() == batch.log_time.tolist()


def test_unchunked_file_reads_whole(tmp_path: Path) -> None:
    messages = robot_messages(JAZZY, readings=20)
    path = write_mcap(tmp_path / "flat.mcap", messages, JAZZY, chunked=False)
    assert Counter(read_all(path)) == expected(messages, JAZZY)
    with open_log(path) as log:
        assert not log.damage


def test_decoded_values_equal_what_was_written(tmp_path: Path) -> None:
    messages = robot_messages(JAZZY, readings=30)
    path = write_mcap(tmp_path / "log.mcap", messages, JAZZY)
    want = [m.obj for m in messages if m.topic == "/sonar/range"]
    with open_log(path) as log:
        store = log.typestore_for("/sonar/range")
        got: dict[str, list[np.ndarray]] = {"range": [], "header.frame_id": [], "stamp": []}
        for window in log.iter_windows(["/sonar/range"]):
            d = decode_fields(
                window["/sonar/range"], store, ["range", "header.frame_id", "header.stamp.nanosec"]
            )
            got["range"].append(d["range"])
            got["header.frame_id"].append(d["header.frame_id"])
            got["stamp"].append(d["header.stamp.nanosec"])
        decode = log.decoder("/sonar/range")
        first = next(iter(log.iter_windows(["/sonar/range"])))["/sonar/range"]
        assert decode(first.payload(0)).range == pytest.approx(want[0].range)
    assert np.concatenate(got["range"]).tolist() == [np.float32(m.range) for m in want]
    assert set(np.concatenate(got["header.frame_id"]).tolist()) == {"sonar"}
    assert np.concatenate(got["stamp"]).tolist() == [m.header.stamp.nanosec for m in want]


@pytest.mark.parametrize("store", [HUMBLE, JAZZY], ids=["humble", "jazzy"])
def test_range_of_either_distro_decodes_with_the_files_schema(tmp_path: Path, store) -> None:  # type: ignore[no-untyped-def]
    messages = [
        Msg("/sonar/range", RANGE, 1000 + i, range_msg(store, 1000 + i, 0.5 + i)) for i in range(5)
    ]
    path = write_mcap(tmp_path / "r.mcap", messages, store)
    with open_log(path) as log:
        ts = log.typestore_for("/sonar/range")
        batch = next(iter(log.iter_windows(["/sonar/range"])))["/sonar/range"]
        d = decode_fields(batch, ts, ["range", "max_range"])
    assert d["range"].tolist() == [0.5, 1.5, 2.5, 3.5, 4.5]
    has_variance = "variance" in dict(ts.fielddefs[RANGE][1])
    assert has_variance == (store is JAZZY)


@pytest.mark.parametrize("store", [HUMBLE, JAZZY], ids=["humble", "jazzy"])
def test_empty_schema_falls_back_to_the_distro_that_fits(tmp_path: Path, store) -> None:  # type: ignore[no-untyped-def]
    messages = [
        Msg("/sonar/range", RANGE, 10 + i, range_msg(store, 10 + i, 1.25)) for i in range(3)
    ]
    path = write_mcap(tmp_path / "r.mcap", messages, store, schema="empty")
    with open_log(path) as log:
        ts = log.typestore_for("/sonar/range")
        batch = next(iter(log.iter_windows(["/sonar/range"])))["/sonar/range"]
        assert decode_fields(batch, ts, ["range"])["range"].tolist() == [1.25] * 3
        assert ("humble" if store is HUMBLE else "jazzy") in log.notices[0]


def test_schema_with_an_undefined_type_falls_back_to_a_distro(tmp_path: Path) -> None:
    messages = [
        Msg("/sonar/range", RANGE, 10 + i, range_msg(JAZZY, 10 + i, 0.75)) for i in range(3)
    ]
    path = write_mcap(tmp_path / "r.mcap", messages, JAZZY, chunked=False)
    data = path.read_bytes()
    broken = data.replace(b"builtin_interfaces/Time stamp", b"builtin_interfaces/Tyme stamp")
    assert broken != data
    path.write_bytes(broken)  # the summary CRC breaks too: read by scanning
    with open_log(path) as log:
        ts = log.typestore_for("/sonar/range")
        batch = next(iter(log.iter_windows(["/sonar/range"])))["/sonar/range"]
        assert decode_fields(batch, ts, ["range"])["range"].tolist() == [0.75] * 3
        assert "uses types it does not define: builtin_interfaces/msg/Tyme" in log.notices[0]
        assert "jazzy" in log.notices[1]


PING_IDL = """module my_msgs {
  module msg {
    struct Ping {
      int32 seq;
      string note;
      double value;
    };
  };
};
"""


@pytest.mark.parametrize("framed", [True, False], ids=["rosbag2-framed", "bare"])
def test_ros2idl_schema_of_a_custom_type(tmp_path: Path, framed: bool) -> None:
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_idl(PING_IDL))
    ping = store.types["my_msgs/msg/Ping"]
    text = ("=" * 80 + "\nIDL: my_msgs/msg/Ping\n" if framed else "") + PING_IDL
    path = tmp_path / "idl.mcap"
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start("ros2", "tests")
        sid = writer.register_schema("my_msgs/msg/Ping", "ros2idl", text.encode())
        cid = writer.register_channel("/ping", "cdr", sid, {"offered_qos_profiles": "[]"})
        for i in range(4):
            data = bytes(store.serialize_cdr(ping(i, "n" * i, i / 2), "my_msgs/msg/Ping"))
            writer.add_message(cid, 100 + i, data, 100 + i)
        writer.finish()
    with open_log(path) as log:
        assert log.topics()["/ping"].schema_encoding == "ros2idl"
        ts = log.typestore_for("/ping")
        batch = next(iter(log.iter_windows(["/ping"])))["/ping"]
        got = decode_fields(batch, ts, ["seq", "note", "value"])
    assert got["seq"].tolist() == [0, 1, 2, 3]
    assert got["note"].tolist() == ["", "n", "nn", "nnn"]
    assert got["value"].tolist() == [0.0, 0.5, 1.0, 1.5]


def test_big_endian_payloads_decode(tmp_path: Path) -> None:
    messages = robot_messages(JAZZY, readings=5)
    path = write_mcap(tmp_path / "be.mcap", messages, JAZZY, big_endian=True)
    with open_log(path) as log:
        ts = log.typestore_for("/odom")
        batch = next(iter(log.iter_windows(["/odom"])))["/odom"]
        d = decode_fields(batch, ts, ["pose.pose.position.x", "child_frame_id", "header.stamp.sec"])
    want = [m.obj for m in messages if m.topic == "/odom"][: len(batch)]
    assert d["pose.pose.position.x"].tolist() == [m.pose.pose.position.x for m in want]
    assert set(d["child_frame_id"].tolist()) == {"base_link"}


def test_rosbag2_mcap_folder_and_split_files(tmp_path: Path) -> None:
    first = robot_messages(JAZZY, readings=15)
    second = robot_messages(JAZZY, readings=15, t0=10**10)
    folder = write_split_bag(tmp_path / "bag", [first, second], JAZZY, tmp_path)
    got = read_all(folder)
    assert Counter(got) == expected(first + second, JAZZY)
    times = [t for topic, t, _ in got if topic == "/odom"]
    assert times == sorted(times)
    with open_log(folder) as log:
        assert [p.name for p in log.parts] == ["bag_0.mcap", "bag_1.mcap"]
        assert log.topics()["/odom"].count == sum(m.topic == "/odom" for m in first + second)
        assert not log.damage


def test_rosbag2_mcap_folder_with_zstd_storage(tmp_path: Path) -> None:
    messages = robot_messages(HUMBLE, readings=20)
    folder = write_bag(tmp_path / "bag", messages, HUMBLE, compressed=True)
    assert Counter(read_all(folder)) == expected(messages, HUMBLE)


def test_rosbag2_sqlite3_folder(tmp_path: Path) -> None:
    messages = robot_messages(JAZZY, readings=20)
    folder = write_bag(tmp_path / "bag", messages, JAZZY, storage="sqlite3")
    assert Counter(read_all(folder)) == expected(messages, JAZZY)
    with open_log(folder) as log:
        assert log.parts[0].suffix == ".db3"
        assert log.topics()["/sonar/range"].count == 20
        ts = log.typestore_for("/sonar/range")
        batch = next(iter(log.iter_windows(["/sonar/range"])))["/sonar/range"]
        assert decode_fields(batch, ts, ["range"])["range"][0] == np.float32(0.3)


def test_humble_db3_without_definitions_decodes_with_humble(tmp_path: Path) -> None:
    messages = [Msg("/sonar/range", RANGE, 5 + i, range_msg(HUMBLE, 5 + i, 2.0)) for i in range(4)]
    folder = write_bag(tmp_path / "bag", messages, HUMBLE, storage="sqlite3")
    db = next(folder.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute("DELETE FROM message_definitions")
    with open_log(folder) as log:
        ts = log.typestore_for("/sonar/range")
        assert "variance" not in dict(ts.fielddefs[RANGE][1])
        batch = next(iter(log.iter_windows(["/sonar/range"])))["/sonar/range"]
        assert decode_fields(batch, ts, ["range"])["range"].tolist() == [2.0] * 4


def test_folder_without_metadata_reads_mcaps_in_name_order(tmp_path: Path) -> None:
    first = robot_messages(JAZZY, readings=5)
    second = robot_messages(JAZZY, readings=5, t0=10**10)
    folder = write_split_bag(tmp_path / "bag", [first, second], JAZZY, tmp_path)
    (folder / "metadata.yaml").unlink()
    assert Counter(read_all(folder)) == expected(first + second, JAZZY)
    with open_log(folder) as log:
        assert any("no metadata.yaml" in n for n in log.damage.notes)
        assert not log.damage.data_lost


def test_progress_reaches_the_input_size(tmp_path: Path) -> None:
    path = write_mcap(tmp_path / "log.mcap", robot_messages(JAZZY, readings=30), JAZZY)
    calls: list[tuple[float, float]] = []
    with open_log(path) as log:
        for _ in log.iter_windows(["/odom"], progress=lambda d, t, s: calls.append((d, t))):
            pass
        assert calls[-1] == (log.size_bytes, log.size_bytes) == (path.stat().st_size,) * 2
    assert all(a[0] <= b[0] for a, b in itertools.pairwise(calls))


def test_metadata_records_are_readable(tmp_path: Path) -> None:
    folder = write_bag(tmp_path / "bag", robot_messages(JAZZY, readings=2), JAZZY)
    with open_log(next(folder.glob("*.mcap"))) as log:
        assert "serialized_metadata" in log.metadata()["rosbag2"]


# --- clear errors ---------------------------------------------------------------------------------


def test_missing_path_empty_file_and_not_mcap(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="does not exist"):
        open_log(tmp_path / "nope.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(LogError, match=r"is empty \(0 bytes\)"):
        open_log(tmp_path / "empty.mcap")
    (tmp_path / "text.mcap").write_text("hello, not a log\n")
    with pytest.raises(LogError, match="not an MCAP file"):
        open_log(tmp_path / "text.mcap")


def test_other_profile_is_refused(tmp_path: Path) -> None:
    path = write_mcap(tmp_path / "p.mcap", robot_messages(JAZZY, readings=2), JAZZY, profile="ros1")
    with pytest.raises(LogError, match="profile 'ros1', not 'ros2'"):
        open_log(path)


def test_non_cdr_topic_is_refused_when_used(tmp_path: Path) -> None:
    path = write_mcap(
        tmp_path / "j.mcap", robot_messages(JAZZY, readings=2), JAZZY, encoding="json"
    )
    with open_log(path) as log:
        assert log.topics()["/odom"].message_encoding == "json"
        with pytest.raises(LogError, match="encoded as 'json', not 'cdr'"):
            next(iter(log.iter_windows(["/odom"])))


def test_missing_topic_lists_what_the_log_has(tmp_path: Path) -> None:
    path = write_mcap(tmp_path / "log.mcap", robot_messages(JAZZY, readings=2), JAZZY)
    with open_log(path) as log:
        infos = require_topics(log, {"range": "/sonar/range", "odom": "/odom"})
        assert infos["range"].msgtype == RANGE
        with pytest.raises(LogError) as err:
            require_topics(log, {"range": "/sonar/range", "contact": "/bumper"})
    message = str(err.value)
    assert "has no topic /bumper (the contact topic); it has: " in message
    assert "/odom (nav_msgs/msg/Odometry, 10 messages)" in message
    assert "\n" not in message


def test_unreadable_metadata_yaml(tmp_path: Path) -> None:
    folder = write_bag(tmp_path / "bag", robot_messages(JAZZY, readings=2), JAZZY)
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with pytest.raises(LogError, match="cannot be read as YAML"):
        open_log(folder)
    (folder / "metadata.yaml").write_text("something: else\n")
    with pytest.raises(LogError, match="not a rosbag2 metadata file"):
        open_log(folder)


def test_folder_without_logs(tmp_path: Path) -> None:
    (tmp_path / "x").mkdir()
    with pytest.raises(LogError, match=r"without metadata\.yaml and without \.mcap files"):
        open_log(tmp_path / "x")


def test_topic_names_read_from_the_summary_agree_with_opening_the_log(tmp_path: Path) -> None:
    messages = robot_messages(JAZZY, readings=30)
    path = write_mcap(tmp_path / "log.mcap", messages, JAZZY)
    with open_log(path) as log:
        opened = frozenset(log.topics())
    assert opened == frozenset(TOPICS)
    assert summary_topics(path) == opened  # the intact file's Channel records alone
    assert topic_names(path) == opened
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    bad_crc = tmp_path / "crc.mcap"
    summary_start = int.from_bytes(data[-8 - 20 : -8 - 12], "little")
    bad_crc.write_bytes(
        data[:summary_start] + bytes([data[summary_start] ^ 1]) + data[summary_start + 1 :]
    )
    other = write_mcap(tmp_path / "p.mcap", messages, JAZZY, profile="ros1")
    for damaged in (cut, bad_crc, other):
        assert summary_topics(damaged) is None  # left to opening the file
    with open_log(cut) as log:
        assert topic_names(cut) == frozenset(log.topics())
    with pytest.raises(LogError, match="profile 'ros1', not 'ros2'"):
        topic_names(other)
    folder = write_split_bag(tmp_path / "bag", [messages, messages[:5]], JAZZY, tmp_path)
    assert topic_names(folder) == opened
    with pytest.raises(LogError, match="does not exist"):
        topic_names(tmp_path / "nope.mcap")
