"""Reading throughput: plain ``mcap`` iteration against sonarcal's windows plus bulk decoding.

On a simulator-like log (per range reading ~100 Odometry, ~100 /tf and ~100 PoseStamped messages,
zstd chunks, written with the plain mcap Writer and rosbags' serialiser) it times

(a) ``mcap.reader.make_reader(f).iter_messages(log_time_order=False)`` over every message, and
(b) ``LogFile.iter_windows`` over the topics extract reads, with ``decode_fields`` of the fields it
    needs (the few /tf_static messages through the rosbags decoder),

each as the median of several runs after a warm-up, and reports both as messages of the file per
second and the ratio (b)/(a).
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from sonarcal.logs.rosio import decode_fields, open_log

FIELDS = {
    "/sonar/range": [
        "header.stamp.sec", "header.stamp.nanosec", "header.frame_id", "range", "min_range",
        "max_range", "field_of_view",
    ],
    "/odom": [
        "header.stamp.sec", "header.stamp.nanosec", "header.frame_id", "child_frame_id",
        "pose.pose.position.x", "pose.pose.position.y", "pose.pose.orientation.z",
        "pose.pose.orientation.w",
    ],
    "/bumper/contact": [
        "header.stamp.sec", "header.stamp.nanosec", "header.frame_id", "point.x", "point.y",
    ],
}  # fmt: skip
STATIC = "/tf_static"


def write_log(path: Path, readings: int) -> int:
    """Write the benchmark log; the number of messages written."""
    store = get_typestore(Stores.ROS2_JAZZY)
    t = store.types
    stamp = t["builtin_interfaces/msg/Time"]
    header = t["std_msgs/msg/Header"]
    point, quat, vec = (t[f"geometry_msgs/msg/{n}"] for n in ("Point", "Quaternion", "Vector3"))
    pose = t["geometry_msgs/msg/Pose"]

    def hdr(ns: int, frame: str) -> Any:
        return header(stamp(ns // 10**9, ns % 10**9), frame)

    def tf(ns: int, parent: str, child: str, x: float) -> Any:
        transform = t["geometry_msgs/msg/Transform"](vec(x, 0.0, 0.0), quat(0.0, 0.0, 0.0, 1.0))
        stamped = t["geometry_msgs/msg/TransformStamped"](hdr(ns, parent), child, transform)
        return t["tf2_msgs/msg/TFMessage"]([stamped])

    topics = {
        "/sonar/range": "sensor_msgs/msg/Range", "/odom": "nav_msgs/msg/Odometry",
        "/tf": "tf2_msgs/msg/TFMessage", "/ground_truth/pose": "geometry_msgs/msg/PoseStamped",
        "/bumper/contact": "geometry_msgs/msg/PointStamped", STATIC: "tf2_msgs/msg/TFMessage",
    }  # fmt: skip
    count = 0
    with path.open("wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="sonarcal-benchmark")
        channels = {}
        for topic, msgtype in topics.items():
            text = store.generate_msgdef(msgtype, ros_version=2)[0].encode()
            sid = writer.register_schema(msgtype, "ros2msg", text)
            meta = {"offered_qos_profiles": "[]", "topic_type_hash": store.hash_rihs01(msgtype)}
            channels[topic] = writer.register_channel(topic, "cdr", sid, meta)

        def put(topic: str, ns: int, msg: Any) -> None:
            nonlocal count
            data = store.serialize_cdr(msg, topics[topic])
            writer.add_message(channels[topic], ns, bytes(data), ns)
            count += 1

        put(STATIC, 0, tf(0, "base_link", "sonar", 0.1))
        ns = 10**9
        x = y = yaw = 0.0
        covariance = np.zeros(36)
        for i in range(readings):
            rng = t["sensor_msgs/msg/Range"](hdr(ns, "sonar"), 0, 0.5, 0.05, 4.0, 1.0 + i % 7, 0.0)
            put("/sonar/range", ns, rng)
            for _ in range(100):
                ns += 10_000_000
                x += 0.002 * math.cos(yaw)
                y += 0.002 * math.sin(yaw)
                yaw += 0.001
                q = quat(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
                p = pose(point(x, y, 0.0), q)
                odom = t["nav_msgs/msg/Odometry"](
                    hdr(ns, "odom"), "base_link",
                    t["geometry_msgs/msg/PoseWithCovariance"](p, covariance),
                    t["geometry_msgs/msg/TwistWithCovariance"](
                        t["geometry_msgs/msg/Twist"](vec(0.2, 0, 0), vec(0, 0, 0.1)), covariance
                    ),
                )  # fmt: skip
                put("/odom", ns, odom)
                put("/tf", ns, tf(ns, "odom", "base_link", x))
                put("/ground_truth/pose", ns, t["geometry_msgs/msg/PoseStamped"](hdr(ns, "map"), p))
            if i % 3 == 0:
                put("/bumper/contact", ns, t["geometry_msgs/msg/PointStamped"](
                    hdr(ns, "base_link"), point(0.25, 0.0, 0.0)))  # fmt: skip
            ns += 10_000_000
        writer.finish()
    return count


def plain_mcap(path: Path) -> int:
    with path.open("rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))


def sonarcal_read(path: Path) -> int:
    decoded = 0
    with open_log(path) as log:
        stores = {topic: log.typestore_for(topic) for topic in FIELDS}
        static = log.decoder(STATIC)
        for window in log.iter_windows([*FIELDS, STATIC]):
            for topic, batch in window.items():
                if topic == STATIC:
                    decoded += len([static(p) for p in batch.payloads()])
                else:
                    columns = decode_fields(batch, stores[topic], FIELDS[topic])
                    decoded += len(next(iter(columns.values())))
    return decoded


def median_time(fn: Callable[[Path], int], path: Path, repeats: int) -> tuple[float, int]:
    result = fn(path)  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn(path)
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def run(quick: bool) -> dict[str, Any]:
    """Time (a) and (b) on a freshly written log; figures as a dict (also printed)."""
    readings = 120 if quick else 700
    repeats = 3 if quick else 5
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        start = time.perf_counter()
        total = write_log(path, readings)
        write_s = time.perf_counter() - start
        a_s, a_n = median_time(plain_mcap, path, repeats)
        b_s, b_n = median_time(sonarcal_read, path, repeats)
        size = path.stat().st_size
    assert a_n == total
    result = {
        "messages": total,
        "file_mb": round(size / 2**20, 1),
        "write_s": round(write_s, 2),
        "decoded_messages": b_n,
        "plain_mcap_s": round(a_s, 3),
        "plain_mcap_msg_per_s": round(total / a_s),
        "sonarcal_s": round(b_s, 3),
        "sonarcal_msg_per_s": round(total / b_s),
        "ratio": round(a_s / b_s, 2),
    }
    print(
        f"{total:,} messages ({result['file_mb']} MiB): plain mcap {total / a_s:,.0f} msg/s, "
        f"sonarcal windows + decode_fields {total / b_s:,.0f} msg/s "
        f"({b_n:,} messages decoded), ratio (b)/(a) = {a_s / b_s:.2f}"
    )
    return result


if __name__ == "__main__":
    run(quick=False)
