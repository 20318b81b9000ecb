"""A robot that ranges continuously while it drives: a simulated log for ``convert`` to map.

``sonarcal simulate`` takes one reading per sense-and-drive episode (what training needs). At run
time a robot ranges all the time; :func:`write_ranging_log` replays the simulator's drive (the
same worlds, paths, odometry and ground truth) with a reading at *every* odometry sample, the
sonar simulated at the true sensor pose, and writes the topics of SPEC §3 as ``simulate`` does
(``/sonar/range``, ``/odom``, ``/tf``, ``/tf_static``, ``/ground_truth/pose`` and ``/map``, no
bumper). Tests and the convert benchmark use it; with ``sonarcal/data/test_drive.toml`` it is a
continuous drive through one room.

With a ``ring`` the readings come from the ring's transducers in turn (odometry sample *j* fires
transducer *j* mod *t*, as ARIA cycles its ring one transducer at a time), each simulated at its
own mount and published as ``sensor_msgs/msg/Range`` on ``/sonar/<i>`` in frame ``sonar_<i>``, its
mount on ``/tf_static``: a ring log with as many readings as the single sonar's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from ..core.outputs import atomic_output
from ..core.ring import Ring
from ..sim import SimConfig, World, configured_world, read_ranges, run_simulation
from .rosio.cdr.encode import (
    ros_stamp,
    transform_values,
    yaw_quaternion,
)
from .rosio.mcap.writer import LogWriter
from .simlog import RingRangeEncoder, _EpisodeEncoder, _ns, simulation_metadata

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
    ring: tuple[RingRangeEncoder, NDArray[np.int64]] | None = None,
) -> None:
    """One batch of samples (k,): a reading (by the transducers ``ring`` fires, else the sonar),
    odometry, ``/tf`` and the true pose at each."""
    k = time_s.shape[0]
    time_ns = _ns(time_s)
    stamp = ros_stamp(time_ns)
    header = {"header.stamp.sec": stamp["sec"], "header.stamp.nanosec": stamp["nanosec"]}
    odom_qz, odom_qw = yaw_quaternion(pose_odom[:, 2])
    true_qz, true_qw = yaw_quaternion(pose_true[:, 2])
    if ring is None:
        range_channels = np.full(k, encoder.ch_range)
        payloads = encoder.range.encode(k, {**header, "range": ranges})
    else:
        range_channels, payloads = ring[0].encode(header, ranges, ring[1])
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
    others = np.repeat(np.array([encoder.ch_odom, encoder.ch_tf, encoder.ch_pose]), k)
    writer.write_interleaved(
        np.concatenate([range_channels, others]), np.tile(time_ns, 4), payloads
    )


def write_ranging_log(
    path: Path,
    config: SimConfig,
    *,
    episodes: int,
    seed: int = 0,
    force: bool = False,
    ring: Ring | None = None,
) -> int:
    """Simulate ``episodes`` of driving and write a reading at every odometry sample, by the
    sonar at ``config.sonar.mount`` or by the transducers of ``ring`` in turn.

    Returns:
        The number of readings written.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(6)[5])  # the sonar's own
    mount = np.asarray(config.sonar.mount, dtype=np.float64)
    readings = 0
    fixed = configured_world(config)
    with (
        atomic_output(Path(path), force=force) as tmp,
        tmp.open("wb") as stream,
        LogWriter(stream) as writer,
    ):
        meta = simulation_metadata(config, seed=seed, episodes=episodes)
        writer.metadata("sonarcal", {**meta, "command": "ranging-log"})
        encoder = _EpisodeEncoder(writer, config, ring)
        encoder.write_mounts()
        rings = encoder.ring
        world: World | None = None
        for episode in run_simulation(config, episodes=episodes, seed=seed, world=fixed):
            if episode.world is not None:
                world = episode.world
                map_ns = _ns(np.array([episode.reading_time]))
                writer.write(
                    encoder.ch_map, map_ns, [encoder.ground_truth_map(world, episode.reading_time)]
                )
            assert world is not None  # the first episode always carries its world
            for start in range(0, episode.motion_time.shape[0], _BATCH):
                part = slice(start, start + _BATCH)
                k = episode.pose_true[part].shape[0]
                fire = (readings + np.arange(k)) % (1 if ring is None else len(ring))
                mounts = mount[None] if ring is None else ring.poses[fire]
                sensor = se2.compose(episode.pose_true[part], mounts)
                ranges = read_ranges(world, sensor, config.sonar, rng=rng)
                _write_samples(
                    writer,
                    encoder,
                    episode.motion_time[part],
                    ranges=ranges,
                    pose_odom=episode.pose_odom[part],
                    pose_true=episode.pose_true[part],
                    ring=None if rings is None else (rings, fire),
                )
                readings += ranges.shape[0]
    return readings
