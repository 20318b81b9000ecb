"""``sonarcal simulate``'s adapter: the simulator's episodes written as a ROS 2 MCAP log.

Topics, types and frames are SPEC §3's. ``header.stamp`` equals the log time; log time is the
simulation clock plus :data:`START_TIME_NS`. Messages of one episode are encoded in batches with
numpy (:class:`~sonarcal.logs.rosio.encode.BatchEncoder`) and written in log-time order.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._version import __version__
from ..core.outputs import atomic_output
from ..core.progress import ProgressFn, no_progress
from ..sim.config import SimConfig, config_to_dict
from ..sim.mapping import mapping_readings, run_mapping_drive
from ..sim.simulator import Episode, SimulationStats, run_simulation
from ..sim.world import World, rasterise
from .rosio.encode import (
    BatchEncoder,
    ros_stamp,
    transform_encoder,
    transform_values,
    yaw_quaternion,
)
from .rosio.writer import LogWriter
from .topics import (
    CONTACT_TOPIC,
    GRID_TYPE,
    ODOM_TOPIC,
    ODOM_TYPE,
    POINT_TYPE,
    POSE_TYPE,
    RANGE_TOPIC,
    RANGE_TYPE,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TF_TYPE,
    TRUE_MAP_TOPIC,
    TRUE_POSE_TOPIC,
)

START_TIME_NS = 1_767_225_600 * 10**9  # 2026-01-01T00:00:00Z: simulated logs look like recordings
FLUSH_EVERY_NS = 10 * 10**9  # close a chunk every 10 s of log time: a killed run keeps the rest

SONAR_FRAME = "sonar"


def _ns(seconds: NDArray[np.float64] | float) -> NDArray[np.int64]:
    return START_TIME_NS + np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype(np.int64)


class _EpisodeEncoder:
    """Turns an :class:`Episode` into (channel ids, log times, payloads) for the writer."""

    def __init__(self, writer: LogWriter, config: SimConfig):
        store = writer.typestore
        self.config = config
        self.writer = writer
        self.ch_range = writer.channel(RANGE_TOPIC, RANGE_TYPE)
        self.ch_odom = writer.channel(ODOM_TOPIC, ODOM_TYPE)
        self.ch_contact = writer.channel(CONTACT_TOPIC, POINT_TYPE)
        self.ch_tf = writer.channel(TF_TOPIC, TF_TYPE)
        self.ch_tf_static = writer.channel(TF_STATIC_TOPIC, TF_TYPE, latched=True)
        self.ch_pose = writer.channel(TRUE_POSE_TOPIC, POSE_TYPE)
        self.ch_map = writer.channel(TRUE_MAP_TOPIC, GRID_TYPE, latched=True)
        sonar = config.sonar
        self.range = BatchEncoder(
            store,
            RANGE_TYPE,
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
            ODOM_TYPE,
            strings={"header.frame_id": "odom", "child_frame_id": "base_link"},
            constants={"pose.pose.orientation.w": 1.0},
        )
        self.tf = transform_encoder(store, "odom", "base_link")
        self.tf_static = transform_encoder(store, "base_link", SONAR_FRAME)
        self.pose = BatchEncoder(store, POSE_TYPE, strings={"header.frame_id": "map"})
        self.contact = BatchEncoder(store, POINT_TYPE, strings={"header.frame_id": "base_link"})

    def static_transform(self) -> tuple[int, NDArray[np.int64], list[bytes]]:
        """The ``base_link`` → ``sonar`` mount, once at the start of the log."""
        time_ns = _ns(np.zeros(1))
        mount = np.asarray(self.config.sonar.mount, dtype=np.float64).reshape(1, 3)
        return (
            self.ch_tf_static,
            time_ns,
            self.tf_static.encode(1, transform_values(time_ns, mount)),
        )

    def ground_truth_map(self, world: World, time_s: float) -> bytes:
        resolution = self.config.world.map_resolution
        data, origin = rasterise(world, resolution)
        height, width = data.shape
        encoder = BatchEncoder(
            self.writer.typestore,
            GRID_TYPE,
            strings={"header.frame_id": "map"},
            sequences={"data": data.size},
        )
        stamp = ros_stamp(_ns(np.array([time_s])))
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
        stamp = ros_stamp(motion_ns)
        odom_qz, odom_qw = yaw_quaternion(ep.pose_odom[:, 2])
        true_qz, true_qw = yaw_quaternion(ep.pose_true[:, 2])
        reading_ns = _ns(np.array([ep.reading_time]))
        reading_stamp = ros_stamp(reading_ns)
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
        payloads += self.tf.encode(k, transform_values(motion_ns, ep.pose_odom))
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
            contact_stamp = ros_stamp(contact_ns)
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
    with (
        atomic_output(Path(path), force=force) as tmp,
        tmp.open("wb") as stream,
        LogWriter(stream) as writer,
    ):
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
    return stats, writer.messages_written
