"""Log writers and message builders shared by the rosio tests, and checks of the writers themselves.

Logs are written with other libraries than sonarcal's reader: ``mcap.writer.Writer`` with rosbags'
``serialize_cdr`` and ros2msg schemas from ``typestore.generate_msgdef``, and rosbags' own rosbag2
``Writer``. Which message sits in which chunk is read back with ``mcap``'s reader, as an oracle.
"""

from __future__ import annotations

import io
import itertools
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from rosbags.rosbag2 import Writer as BagWriter
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
JAZZY = get_typestore(Stores.ROS2_JAZZY)

RANGE = "sensor_msgs/msg/Range"
ODOM = "nav_msgs/msg/Odometry"
POINT = "geometry_msgs/msg/PointStamped"
POSE = "geometry_msgs/msg/PoseStamped"
TF = "tf2_msgs/msg/TFMessage"
BOOL = "std_msgs/msg/Bool"


@dataclass(frozen=True)
class Msg:
    """One message to write: topic, ROS type, log time (ns), rosbags message object."""

    topic: str
    msgtype: str
    log_time: int
    obj: Any


def header(store: Typestore, t_ns: int, frame: str) -> Any:
    time = store.types["builtin_interfaces/msg/Time"](t_ns // 10**9, t_ns % 10**9)
    return store.types["std_msgs/msg/Header"](time, frame)


def range_msg(store: Typestore, t_ns: int, value: float, frame: str = "sonar") -> Any:
    cls = store.types[RANGE]
    args: list[Any] = [header(store, t_ns, frame), 0, 0.4, 0.05, 4.0, value]
    if "variance" in dict(store.fielddefs[RANGE][1]):
        args.append(0.01)
    return cls(*args)


def odom_msg(store: Typestore, t_ns: int, x: float, y: float, yaw: float) -> Any:
    t = store.types
    pose = t["geometry_msgs/msg/Pose"](
        t["geometry_msgs/msg/Point"](x, y, 0.0),
        t["geometry_msgs/msg/Quaternion"](0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)),
    )
    twist = t["geometry_msgs/msg/Twist"](
        t["geometry_msgs/msg/Vector3"](0.2, 0.0, 0.0), t["geometry_msgs/msg/Vector3"](0, 0, 0.1)
    )
    return t[ODOM](
        header(store, t_ns, "odom"),
        "base_link",
        t["geometry_msgs/msg/PoseWithCovariance"](pose, np.arange(36, dtype=np.float64)),
        t["geometry_msgs/msg/TwistWithCovariance"](twist, np.zeros(36)),
    )


def point_msg(store: Typestore, t_ns: int, x: float, y: float) -> Any:
    point = store.types["geometry_msgs/msg/Point"](x, y, 0.0)
    return store.types[POINT](header(store, t_ns, "base_link"), point)


def tf_msg(store: Typestore, t_ns: int, parent: str, child: str, x: float) -> Any:
    t = store.types
    transform = t["geometry_msgs/msg/Transform"](
        t["geometry_msgs/msg/Vector3"](x, 0.0, 0.1), t["geometry_msgs/msg/Quaternion"](0, 0, 0, 1)
    )
    stamped = t["geometry_msgs/msg/TransformStamped"](header(store, t_ns, parent), child, transform)
    return t[TF]([stamped])


def robot_messages(store: Typestore, *, readings: int = 60, t0: int = 10**9) -> list[Msg]:
    """A sense-and-drive-like stream: per reading a Range, 5 Odometry, a /tf, maybe a contact."""
    out = [Msg("/tf_static", TF, t0, tf_msg(store, t0, "base_link", "sonar", 0.1))]
    for i in range(readings):
        t = t0 + (i + 1) * 100_000_000
        out.append(Msg("/sonar/range", RANGE, t, range_msg(store, t, 0.3 + 0.01 * i)))
        for j in range(5):
            tj = t + j * 20_000_000
            out.append(Msg("/odom", ODOM, tj, odom_msg(store, tj, 0.01 * i, 0.002 * j, 0.1 * j)))
        out.append(Msg("/tf", TF, t + 1, tf_msg(store, t + 1, "odom", "base_link", 0.01 * i)))
        if i % 7 == 3:
            out.append(
                Msg("/bumper/contact", POINT, t + 90_000_000, point_msg(store, t, 0.25, 0.0))
            )
    return out


COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}


def write_mcap(
    path: Path,
    messages: list[Msg],
    store: Typestore,
    *,
    compression: str = "zstd",
    chunk_size: int = 4096,
    chunked: bool = True,
    profile: str = "ros2",
    schema: str = "msg",
    encoding: str = "cdr",
    flush_every: int = 0,
    big_endian: bool = False,
) -> Path:
    """Write ``messages`` as MCAP with the plain mcap Writer and rosbags' CDR serialiser.

    ``schema``: "msg" (ros2msg text from generate_msgdef) or "empty" (encoding "" and no text).
    ``flush_every``: end a chunk after that many messages (0: by ``chunk_size`` only).
    """
    with path.open("wb") as f:
        writer = Writer(
            f, chunk_size=chunk_size, compression=COMPRESSION[compression], use_chunking=chunked
        )
        writer.start(profile=profile, library="sonarcal-tests")
        channels: dict[str, int] = {}
        for k, m in enumerate(messages):
            if m.topic not in channels:
                if schema == "msg":
                    text = store.generate_msgdef(m.msgtype, ros_version=2)[0].encode()
                    sid = writer.register_schema(m.msgtype, "ros2msg", text)
                else:
                    sid = writer.register_schema(m.msgtype, "", b"")
                channels[m.topic] = writer.register_channel(
                    m.topic,
                    encoding,
                    sid,
                    {"offered_qos_profiles": "[]", "topic_type_hash": store.hash_rihs01(m.msgtype)},
                )
            data = bytes(store.serialize_cdr(m.obj, m.msgtype, little_endian=not big_endian))
            writer.add_message(channels[m.topic], m.log_time, data, m.log_time)
            if flush_every and (k + 1) % flush_every == 0:
                writer.flush()
        writer.finish()
    return path


def write_bag(
    folder: Path,
    messages: list[Msg],
    store: Typestore,
    *,
    storage: str = "mcap",
    compressed: bool = False,
) -> Path:
    """Write a rosbag2 folder with rosbags' own Writer (storage ``mcap`` or ``sqlite3``)."""
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = BagWriter(folder, version=9, storage_plugin=plugin)
    if compressed:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        connections: dict[str, Any] = {}
        for m in messages:
            if m.topic not in connections:
                connections[m.topic] = writer.add_connection(m.topic, m.msgtype, typestore=store)
            writer.write(connections[m.topic], m.log_time, store.serialize_cdr(m.obj, m.msgtype))
    return folder


def write_split_bag(folder: Path, parts: list[list[Msg]], store: Typestore, tmp: Path) -> Path:
    """A rosbag2 folder of several ``.mcap`` files (as a split recording), metadata listing them."""
    folder.mkdir()
    names = []
    yaml = YAML(typ="safe", pure=True)
    info: dict[str, Any] = {}
    for k, part in enumerate(parts):
        one = write_bag(tmp / f"part{k}", part, store)
        name = f"{folder.name}_{k}.mcap"
        shutil.move(one / f"part{k}.mcap", folder / name)
        meta = yaml.load((one / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        info = info or meta
        names.append(name)
    info["relative_file_paths"] = names
    info["files"] = [{"path": n} for n in names]
    stream = io.StringIO()
    yaml.dump({"rosbag2_bagfile_information": info}, stream)
    (folder / "metadata.yaml").write_text(stream.getvalue())
    return folder


@dataclass(frozen=True)
class ChunkFacts:
    """A chunk of an intact file as ``mcap`` reads it: its byte range and its messages."""

    start: int
    end: int
    data_offset: int
    compression: str
    messages: list[tuple[str, int, bytes]]  # topic, log time, payload


def chunk_facts(path: Path) -> list[ChunkFacts]:
    """Every chunk of an intact MCAP file, in file order, read with ``mcap`` (the oracle)."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        topics = {cid: ch.topic for cid, ch in summary.channels.items()}
        out = []
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            f.seek(index.chunk_start_offset)
            record = next(iter(StreamReader(f, skip_magic=True, emit_chunks=True).records))
            messages = [
                (topics[r.channel_id], r.log_time, r.data)
                for r in breakup_chunk(record)
                if hasattr(r, "log_time")
            ]
            header = 9 + 8 + 8 + 8 + 4 + 4 + len(index.compression) + 8
            out.append(
                ChunkFacts(
                    index.chunk_start_offset,
                    index.chunk_start_offset + index.chunk_length,
                    index.chunk_start_offset + header,
                    index.compression,
                    messages,
                )
            )
    return out


def read_all(path: Path, topics: list[str] | None = None) -> list[tuple[str, int, bytes]]:
    """Every (topic, log time, payload) that sonarcal's reader yields, in yield order."""
    from sonarcal.logs.rosio import open_log

    with open_log(path) as log:
        wanted = topics if topics is not None else list(log.topics())
        return [
            (topic, int(t), payload)
            for window in log.iter_windows(wanted)
            for topic, batch in sorted(window.items())
            for t, payload in zip(batch.log_time.tolist(), batch.payloads(), strict=True)
        ]


def test_chunk_facts_see_every_message_written(tmp_path: Path) -> None:
    messages = robot_messages(JAZZY, readings=10)
    path = write_mcap(tmp_path / "a.mcap", messages, JAZZY)
    facts = chunk_facts(path)
    assert len(facts) > 3
    assert sum(len(c.messages) for c in facts) == len(messages)
    assert all(a.end <= b.start for a, b in itertools.pairwise(facts))


def test_split_bag_lists_its_files_in_order(tmp_path: Path) -> None:
    parts = [robot_messages(JAZZY, readings=3), robot_messages(JAZZY, readings=3, t0=10**10)]
    folder = write_split_bag(tmp_path / "bag", parts, JAZZY, tmp_path)
    meta = YAML(typ="safe", pure=True).load((folder / "metadata.yaml").read_text())
    assert meta["rosbag2_bagfile_information"]["relative_file_paths"] == [
        "bag_0.mcap",
        "bag_1.mcap",
    ]
