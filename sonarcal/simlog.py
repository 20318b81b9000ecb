"""``sonarcal simulate``'s adapter: the simulator's episodes written as a ROS 2 MCAP log.

Topics, types and frames are SPEC §3's. ``header.stamp`` equals the log time; log time is the
simulation clock plus :data:`START_TIME_NS`. Messages of one episode are encoded in batches with
numpy (:class:`~sonarcal.rosio.encode.BatchEncoder`) and written in log-time order.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._version import __version__
from .outputs import atomic_output
from .reporting import ProgressFn, no_progress
from .rosio.encode import BatchEncoder, yaw_quaternion
from .rosio.writer import LogWriter
from .sim.config import SimConfig, config_to_dict
from .sim.mapping import mapping_readings, run_mapping_drive
from .sim.simulator import Episode, SimulationStats, run_simulation
from .sim.world import World, rasterise

START_TIME_NS = 1_767_225_600 * 10**9  # 2026-01-01T00:00:00Z: simulated logs look like recordings
FLUSH_EVERY_NS = 10 * 10**9  # close a chunk every 10 s of log time: a killed run keeps the rest

RANGE_TOPIC = "/sonar/range"
ODOM_TOPIC = "/odom"
CONTACT_TOPIC = "/bumper/contact"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
TRUE_POSE_TOPIC = "/ground_truth/pose"
TRUE_MAP_TOPIC = "/ground_truth/map"
SONAR_FRAME = "sonar"


def _stamp(time_ns: NDArray[np.int64]) -> dict[str, NDArray[np.int64]]:
    return {"sec": time_ns // 10**9, "nanosec": time_ns % 10**9}


def _ns(seconds: NDArray[np.float64] | float) -> NDArray[np.int64]:
    return START_TIME_NS + np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype(np.int64)


class _EpisodeEncoder:
    """Turns an :class:`Episode` into (channel ids, log times, payloads) for the writer."""

    def __init__(self, writer: LogWriter, config: SimConfig):
        store = writer.typestore
        self.config = config
        self.writer = writer
        self.ch_range = writer.channel(RANGE_TOPIC, "sensor_msgs/msg/Range")
        self.ch_odom = writer.channel(ODOM_TOPIC, "nav_msgs/msg/Odometry")
        self.ch_contact = writer.channel(CONTACT_TOPIC, "geometry_msgs/msg/PointStamped")
        self.ch_tf = writer.channel(TF_TOPIC, "tf2_msgs/msg/TFMessage")
        self.ch_tf_static = writer.channel(TF_STATIC_TOPIC, "tf2_msgs/msg/TFMessage", latched=True)
        self.ch_pose = writer.channel(TRUE_POSE_TOPIC, "geometry_msgs/msg/PoseStamped")
        self.ch_map = writer.channel(TRUE_MAP_TOPIC, "nav_msgs/msg/OccupancyGrid", latched=True)
        sonar = config.sonar
        self.range = BatchEncoder(
            store,
            "sensor_msgs/msg/Range",
            strings={"header.frame_id": SONAR_FRAME},
            constants={
                "radiation_type": 0,  # ULTRASOUND
                "field_of_view": sonar.field_of_view,
                "min_range": sonar.min_range,
                "max_range": sonar.max_range,
            },
        )
        self.odom = BatchEncoder(
            store,
            "nav_msgs/msg/Odometry",
            strings={"header.frame_id": "odom", "child_frame_id": "base_link"},
            constants={"pose.pose.orientation.w": 1.0},
        )
        self.tf = self._transform_encoder("odom", "base_link")
        self.tf_static = self._transform_encoder("base_link", SONAR_FRAME)
        self.pose = BatchEncoder(
            store, "geometry_msgs/msg/PoseStamped", strings={"header.frame_id": "map"}
        )
        self.contact = BatchEncoder(
            store, "geometry_msgs/msg/PointStamped", strings={"header.frame_id": "base_link"}
        )

    def _transform_encoder(self, parent: str, child: str) -> BatchEncoder:
        return BatchEncoder(
            self.writer.typestore,
            "tf2_msgs/msg/TFMessage",
            strings={
                "transforms.0.header.frame_id": parent,
                "transforms.0.child_frame_id": child,
            },
            sequences={"transforms": 1},
        )

    @staticmethod
    def _transform_values(time_ns: NDArray[np.int64], pose: NDArray[np.float64]) -> dict[str, Any]:
        qz, qw = yaw_quaternion(pose[:, 2])
        stamp = _stamp(time_ns)
        return {
            "transforms.0.header.stamp.sec": stamp["sec"],
            "transforms.0.header.stamp.nanosec": stamp["nanosec"],
            "transforms.0.transform.translation.x": pose[:, 0],
            "transforms.0.transform.translation.y": pose[:, 1],
            "transforms.0.transform.rotation.z": qz,
            "transforms.0.transform.rotation.w": qw,
        }

    def static_transform(self) -> tuple[int, NDArray[np.int64], list[bytes]]:
        """The ``base_link`` → ``sonar`` mount, once at the start of the log."""
        time_ns = _ns(np.zeros(1))
        mount = np.asarray(self.config.sonar.mount, dtype=np.float64).reshape(1, 3)
        return (
            self.ch_tf_static,
            time_ns,
            self.tf_static.encode(1, self._transform_values(time_ns, mount)),
        )

    def ground_truth_map(self, world: World, time_s: float) -> bytes:
        resolution = self.config.world.map_resolution
        data, origin = rasterise(world, resolution)
        height, width = data.shape
        encoder = BatchEncoder(
            self.writer.typestore,
            "nav_msgs/msg/OccupancyGrid",
            strings={"header.frame_id": "map"},
            sequences={"data": data.size},
        )
        stamp = _stamp(_ns(np.array([time_s])))
        values = {
            "header.stamp.sec": stamp["sec"],
            "header.stamp.nanosec": stamp["nanosec"],
            "info.map_load_time.sec": stamp["sec"],
            "info.map_load_time.nanosec": stamp["nanosec"],
            "info.resolution": resolution,
            "info.width": width,
            "info.height": height,
            "info.origin.position.x": origin[0],
            "info.origin.position.y": origin[1],
            "info.origin.orientation.w": 1.0,
            "data": data.reshape(1, -1),
        }
        return encoder.encode(1, values)[0]

    def episode(self, ep: Episode) -> tuple[NDArray[np.int64], NDArray[np.int64], list[bytes]]:
        """All messages of one episode: (channel ids, log times ns, payloads)."""
        k = ep.motion_time.shape[0]
        motion_ns = _ns(ep.motion_time)
        stamp = _stamp(motion_ns)
        odom_qz, odom_qw = yaw_quaternion(ep.pose_odom[:, 2])
        true_qz, true_qw = yaw_quaternion(ep.pose_true[:, 2])
        reading_ns = _ns(np.array([ep.reading_time]))
        reading_stamp = _stamp(reading_ns)
        payloads = self.range.encode(
            1,
            {
                "header.stamp.sec": reading_stamp["sec"],
                "header.stamp.nanosec": reading_stamp["nanosec"],
                "range": ep.reading_range,
            },
        )
        channels = [np.full(1, self.ch_range)]
        times = [reading_ns]
        payloads += self.odom.encode(
            k,
            {
                "header.stamp.sec": stamp["sec"],
                "header.stamp.nanosec": stamp["nanosec"],
                "pose.pose.position.x": ep.pose_odom[:, 0],
                "pose.pose.position.y": ep.pose_odom[:, 1],
                "pose.pose.orientation.z": odom_qz,
                "pose.pose.orientation.w": odom_qw,
                "twist.twist.linear.x": ep.twist_base[:, 0],
                "twist.twist.linear.y": ep.twist_base[:, 1],
                "twist.twist.angular.z": ep.twist_base[:, 2],
            },
        )
        payloads += self.tf.encode(k, self._transform_values(motion_ns, ep.pose_odom))
        payloads += self.pose.encode(
            k,
            {
                "header.stamp.sec": stamp["sec"],
                "header.stamp.nanosec": stamp["nanosec"],
                "pose.position.x": ep.pose_true[:, 0],
                "pose.position.y": ep.pose_true[:, 1],
                "pose.orientation.z": true_qz,
                "pose.orientation.w": true_qw,
            },
        )
        channels += [np.full(k, self.ch_odom), np.full(k, self.ch_tf), np.full(k, self.ch_pose)]
        times += [motion_ns, motion_ns, motion_ns]
        if ep.contact_time is not None and ep.contact_base is not None:
            contact_ns = _ns(np.array([ep.contact_time]))
            contact_stamp = _stamp(contact_ns)
            payloads += self.contact.encode(
                1,
                {
                    "header.stamp.sec": contact_stamp["sec"],
                    "header.stamp.nanosec": contact_stamp["nanosec"],
                    "point.x": ep.contact_base[0],
                    "point.y": ep.contact_base[1],
                },
            )
            channels.append(np.full(1, self.ch_contact))
            times.append(contact_ns)
        if ep.world is not None:
            payloads.append(self.ground_truth_map(ep.world, ep.reading_time))
            channels.append(np.full(1, self.ch_map))
            times.append(reading_ns)
        return np.concatenate(channels), np.concatenate(times), payloads


def simulation_metadata(config: SimConfig, *, seed: int, episodes: int) -> dict[str, str]:
    """The MCAP metadata record ``sonarcal``: everything needed to reproduce the log."""
    entropy = np.random.SeedSequence(seed).entropy
    return {
        "sonarcal_version": __version__,
        "command": "simulate",
        "episodes": str(episodes),
        "seed": str(seed),
        "seed_entropy": str(entropy),
        "config": json.dumps(config_to_dict(config), sort_keys=True),
    }


def write_simulation_log(
    path: Path,
    config: SimConfig,
    *,
    episodes: int,
    seed: int = 0,
    force: bool = False,
    progress: ProgressFn = no_progress,
) -> tuple[SimulationStats, int]:
    """Run sense-and-drive for ``episodes`` and write the log to ``path`` atomically; with
    ``config.mapping.duration > 0`` a mapping drive of that many seconds instead (``episodes``
    is then ignored: one episode per reading).

    Returns:
        ``(stats, messages)``: the simulation's counters and the number of messages written.
    """
    stats = SimulationStats()
    mapping = config.mapping.duration > 0
    if mapping:
        episodes = mapping_readings(config)
    with atomic_output(Path(path), force=force) as tmp, tmp.open("wb") as stream:
        writer = LogWriter(stream)
        writer.metadata("sonarcal", simulation_metadata(config, seed=seed, episodes=episodes))
        encoder = _EpisodeEncoder(writer, config)
        writer.write(*encoder.static_transform())
        next_flush = START_TIME_NS + FLUSH_EVERY_NS
        run = (
            run_mapping_drive(config, seed=seed)
            if mapping
            else run_simulation(config, episodes=episodes, seed=seed)
        )
        for episode in run:
            channels, times, payloads = encoder.episode(episode)
            writer.write_interleaved(channels, times, payloads)
            stats.add(episode)
            if times.max() >= next_flush:
                writer.flush()
                next_flush = int(times.max()) + FLUSH_EVERY_NS
            progress(episode.index + 1, episodes, "")
        writer.finish()
    return stats, writer.messages_written
