"""A robot that ranges continuously while it drives: a simulated log for ``convert`` to map.

``sonarcal simulate`` takes one reading per sense-and-drive episode (what training needs). At run
time a robot ranges all the time; :func:`write_ranging_log` replays the simulator's drive (the
same worlds, paths, odometry and ground truth) with a reading at *every* odometry sample, the
sonar simulated at the true sensor pose, and writes the topics of SPEC §3 as ``simulate`` does
(``/sonar/range``, ``/odom``, ``/tf``, ``/tf_static``, ``/ground_truth/pose`` and ``/map``, no
bumper). Tests and the convert benchmark use it; with ``sonarcal/data/test_drive.toml`` it is a
continuous drive through one room.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..core.outputs import atomic_output
from ..sim import SimConfig, World, read_ranges, run_simulation
from ..sim.motion import compose
from .rosio.encode import ros_stamp, transform_values, yaw_quaternion
from .rosio.writer import LogWriter
from .simlog import _EpisodeEncoder, _ns, simulation_metadata

FloatArray = NDArray[np.float64]
_BATCH = 2048  # samples encoded and written at a time


def _write_samples(
    writer: LogWriter,
    encoder: _EpisodeEncoder,
    time_s: FloatArray,
    *,
    ranges: FloatArray,
    pose_odom: FloatArray,
    pose_true: FloatArray,
) -> None:
    k = time_s.shape[0]
    time_ns = _ns(time_s)
    stamp = ros_stamp(time_ns)
    header = {"header.stamp.sec": stamp["sec"], "header.stamp.nanosec": stamp["nanosec"]}
    odom_qz, odom_qw = yaw_quaternion(pose_odom[:, 2])
    true_qz, true_qw = yaw_quaternion(pose_true[:, 2])
    payloads = encoder.range.encode(k, {**header, "range": ranges})
    payloads += encoder.odom.encode(
        k,
        {
            **header,
            "pose.pose.position.x": pose_odom[:, 0],
            "pose.pose.position.y": pose_odom[:, 1],
            "pose.pose.orientation.z": odom_qz,
            "pose.pose.orientation.w": odom_qw,
        },
    )
    payloads += encoder.tf.encode(k, transform_values(time_ns, pose_odom))
    payloads += encoder.pose.encode(
        k,
        {
            **header,
            "pose.position.x": pose_true[:, 0],
            "pose.position.y": pose_true[:, 1],
            "pose.orientation.z": true_qz,
            "pose.orientation.w": true_qw,
        },
    )
    channels = np.repeat(
        np.array([encoder.ch_range, encoder.ch_odom, encoder.ch_tf, encoder.ch_pose]), k
    )
    writer.write_interleaved(channels, np.tile(time_ns, 4), payloads)


def write_ranging_log(
    path: Path, config: SimConfig, *, episodes: int, seed: int = 0, force: bool = False
) -> int:
    """Simulate ``episodes`` of driving and write a reading at every odometry sample.

    Returns:
        The number of readings written.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(6)[5])  # the sonar's own
    mount = np.asarray(config.sonar.mount, dtype=np.float64)
    readings = 0
    with (
        atomic_output(Path(path), force=force) as tmp,
        tmp.open("wb") as stream,
        LogWriter(stream) as writer,
    ):
        meta = simulation_metadata(config, seed=seed, episodes=episodes)
        writer.metadata("sonarcal", {**meta, "command": "ranging-log"})
        encoder = _EpisodeEncoder(writer, config)
        writer.write(*encoder.static_transform())
        world: World | None = None
        for episode in run_simulation(config, episodes=episodes, seed=seed):
            if episode.world is not None:
                world = episode.world
                map_ns = _ns(np.array([episode.reading_time]))
                writer.write(
                    encoder.ch_map, map_ns, [encoder.ground_truth_map(world, episode.reading_time)]
                )
            assert world is not None  # the first episode always carries its world
            for start in range(0, episode.motion_time.shape[0], _BATCH):
                part = slice(start, start + _BATCH)
                sensor = compose(episode.pose_true[part], mount)
                ranges = read_ranges(world, sensor, config.sonar, rng=rng)
                _write_samples(
                    writer,
                    encoder,
                    episode.motion_time[part],
                    ranges=ranges,
                    pose_odom=episode.pose_odom[part],
                    pose_true=episode.pose_true[part],
                )
                readings += ranges.shape[0]
    return readings
