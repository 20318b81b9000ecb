"""``sonarcal simulate``'s adapter: the simulator's episodes written as a ROS 2 MCAP log.

Topics, types and frames are SPEC §3's. ``header.stamp`` equals the log time; log time is the
simulation clock plus :data:`START_TIME_NS`. Messages of one episode are encoded in batches with
numpy (:class:`~sonarcal.logs.rosio.cdr.encode.BatchEncoder`) and written in log-time order.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._version import __version__
from ..core.outputs import atomic_output
from ..core.progress import ProgressFn, no_progress
from ..core.ring import Ring, transducer_frame
from ..sim.config import SimConfig, config_to_dict
from ..sim.files import configured_world
from ..sim.mapping import mapping_readings, run_mapping_drive
from ..sim.simulator import Episode, SimulationStats, run_simulation
from ..sim.world import World, rasterise
from .rosio.cdr.encode import (
    BatchEncoder,
    grid_encoder,
    grid_values,
    ros_stamp,
    transform_encoder,
    transform_values,
    yaw_quaternion,
)
from .rosio.mcap.writer import LogWriter
from .topics import (
    BASE_FRAME,
    CONTACT_TOPIC,
    GRID_TYPE,
    MAP_FRAME,
    ODOM_FRAME,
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
    ring_range_topic,
)

START_TIME_NS = 1_767_225_600 * 10**9  # 2026-01-01T00:00:00Z: simulated logs look like recordings
FLUSH_EVERY_NS = 10 * 10**9  # close a chunk every 10 s of log time: a killed run keeps the rest

SONAR_FRAME = "sonar"
FloatArray = NDArray[np.float64]


def _ns(seconds: NDArray[np.float64] | float) -> NDArray[np.int64]:
    return START_TIME_NS + np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype(np.int64)


class RingRangeEncoder:
    """The Range channel and encoder of each transducer of a ring, and its mount."""

    def __init__(self, writer: LogWriter, config: SimConfig, ring: Ring) -> None:
        store, sonar = writer.typestore, config.sonar
        self.ring = ring
        self.channels = np.array(
            [writer.channel(ring_range_topic(int(i)), RANGE_TYPE) for i in ring.ids]
        )
        self.encoders = [
            BatchEncoder(
                store,
                RANGE_TYPE,
                strings={"header.frame_id": transducer_frame(int(i))},
                constants={
                    "radiation_type": 0,  # ULTRASOUND
                    "field_of_view": sonar.field_of_view,
                    "min_range": sonar.min_range,
                    "max_range": sonar.max_range,
                },
            )
            for i in ring.ids
        ]

    def write_mounts(self, writer: LogWriter) -> None:
        """Every transducer's mount ``base_link`` → ``sonar_<i>`` in one ``/tf_static`` message at
        the start (as tf2's static broadcaster sends them: a latched topic keeps one message)."""
        channel = writer.channel(TF_STATIC_TOPIC, TF_TYPE, latched=True)
        time_ns = _ns(np.zeros(1))
        frames = [transducer_frame(i) for i in self.ring.ids.tolist()]
        encoder = transform_encoder(writer.typestore, BASE_FRAME, *frames)
        poses = np.asarray(self.ring.poses, dtype=np.float64)[None]
        writer.write(channel, time_ns, encoder.encode(1, transform_values(time_ns, poses)))

    def encode(
        self, header: dict[str, NDArray[np.int64]], ranges: FloatArray, fire: NDArray[np.int64]
    ) -> tuple[NDArray[np.int64], list[bytes]]:
        """Channels (k,) and payloads of readings ``ranges`` (k,) m by transducers ``fire`` (k,)
        (row indices into the ring)."""
        payloads: list[bytes] = [b""] * ranges.shape[0]
        for index in np.unique(fire).tolist():
            rows = np.flatnonzero(fire == index)
            values = {key: value[rows] for key, value in header.items()}
            encoded = self.encoders[index].encode(rows.size, {**values, "range": ranges[rows]})
            for row, payload in zip(rows.tolist(), encoded, strict=True):
                payloads[row] = payload
        return self.channels[fire], payloads


class _EpisodeEncoder:
    """Turns an :class:`Episode` into (channel ids, log times, payloads) for the writer."""

    def __init__(self, writer: LogWriter, config: SimConfig, ring: Ring | None = None):
        store = writer.typestore
        self.config = config
        self.writer = writer
        self.ring = None if ring is None else RingRangeEncoder(writer, config, ring)
        self.ch_range = writer.channel(RANGE_TOPIC, RANGE_TYPE) if ring is None else -1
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
            strings={"header.frame_id": ODOM_FRAME, "child_frame_id": BASE_FRAME},
            constants={"pose.pose.orientation.w": 1.0},
        )
        self.tf = transform_encoder(store, ODOM_FRAME, BASE_FRAME)
        self.tf_static = transform_encoder(store, BASE_FRAME, SONAR_FRAME)
        self.pose = BatchEncoder(store, POSE_TYPE, strings={"header.frame_id": MAP_FRAME})
        self.contact = BatchEncoder(store, POINT_TYPE, strings={"header.frame_id": BASE_FRAME})

    def write_mounts(self) -> None:
        """The sonar's mount (``base_link`` → ``sonar``), or every ring transducer's, at the
        start of the log."""
        if self.ring is not None:
            self.ring.write_mounts(self.writer)
        else:
            self.writer.write(*self.static_transform())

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
        encoder = grid_encoder(self.writer.typestore, MAP_FRAME, data.size)
        values = grid_values(_ns(np.array([time_s])), resolution, data[None], origin)
        return encoder.encode(1, values)[0]

    def _readings(
        self, ep: Episode
    ) -> tuple[list[NDArray[np.int64]], list[NDArray[np.int64]], list[bytes]]:
        """The episode's Range messages: the sonar's one, or the ring's in firing order."""
        if self.ring is None or ep.ring_ranges is None or ep.ring_times is None:
            ranges, time_ns = np.array([ep.reading_range]), _ns(np.array([ep.reading_time]))
        else:
            ranges, time_ns = ep.ring_ranges, _ns(ep.ring_times)
        stamp = ros_stamp(time_ns)
        header = {"header.stamp.sec": stamp["sec"], "header.stamp.nanosec": stamp["nanosec"]}
        if self.ring is None:
            payloads = self.range.encode(1, {**header, "range": ranges})
            return [np.full(1, self.ch_range)], [time_ns], payloads
        fire = np.arange(len(self.ring.ring)) if ep.ring_fired is None else ep.ring_fired
        ring_channels, payloads = self.ring.encode(header, ranges, fire)
        return [ring_channels], [time_ns], payloads

    def episode(self, ep: Episode) -> tuple[NDArray[np.int64], NDArray[np.int64], list[bytes]]:
        """All messages of one episode: (channel ids, log times ns, payloads)."""
        motion_time, pose_odom, twist, pose_true = _motion(ep)
        k = motion_time.shape[0]
        motion_ns = _ns(motion_time)
        stamp = ros_stamp(motion_ns)
        odom_qz, odom_qw = yaw_quaternion(pose_odom[:, 2])
        true_qz, true_qw = yaw_quaternion(pose_true[:, 2])
        reading_ns = _ns(np.array([ep.reading_time]))
        channels, times, payloads = self._readings(ep)
        payloads += self.odom.encode(
            k,
            {
                "header.stamp.sec": stamp["sec"],
                "header.stamp.nanosec": stamp["nanosec"],
                "pose.pose.position.x": pose_odom[:, 0],
                "pose.pose.position.y": pose_odom[:, 1],
                "pose.pose.orientation.z": odom_qz,
                "pose.pose.orientation.w": odom_qw,
                "twist.twist.linear.x": twist[:, 0],
                "twist.twist.linear.y": twist[:, 1],
                "twist.twist.angular.z": twist[:, 2],
            },
        )
        payloads += self.tf.encode(k, transform_values(motion_ns, pose_odom))
        payloads += self.pose.encode(
            k,
            {
                "header.stamp.sec": stamp["sec"],
                "header.stamp.nanosec": stamp["nanosec"],
                "pose.position.x": pose_true[:, 0],
                "pose.position.y": pose_true[:, 1],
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


def _motion(ep: Episode) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The episode's odometry samples (time, odometry pose, twist, true pose); with a ring, one
    more at its first transducer's firing (at rest at the reading pose), so that every reading
    of the ring has odometry at or before it, the log's first episode's too (a mapping drive's
    ring fires after its step's first sample: nothing to add)."""
    arrays = (ep.motion_time, ep.pose_odom, ep.twist_base, ep.pose_true)
    if ep.ring_times is None or ep.ring_times[0] >= ep.motion_time[0]:
        return arrays
    first = (np.array([ep.ring_times[0]]), ep.pose_odom[:1], np.zeros((1, 3)), ep.pose_true[:1])
    t, odom, twist, true = (np.concatenate([a, b]) for a, b in zip(first, arrays, strict=True))
    return t, odom, twist, true


def simulation_metadata(
    config: SimConfig, *, seed: int, episodes: int, ring: Ring | None = None
) -> dict[str, str]:
    """The MCAP metadata record ``sonarcal``: everything needed to reproduce the log (with a
    ring: its name, transducer poses, cone and limits under ``ring``)."""
    entropy = np.random.SeedSequence(seed).entropy
    extra = {} if ring is None else {"ring": json.dumps(_ring_json(ring), sort_keys=True)}
    return {
        **extra,
        "sonarcal_version": __version__,
        "command": "simulate",
        "episodes": str(episodes),
        "seed": str(seed),
        "seed_entropy": str(entropy),
        "config": json.dumps(config_to_dict(config), sort_keys=True),
    }


def _ring_json(ring: Ring) -> dict[str, object]:
    return {
        "name": ring.name,
        "ids": ring.ids.tolist(),
        "poses": ring.poses.tolist(),
        "field_of_view": ring.field_of_view,
        "min_range": ring.min_range,
        "max_range": ring.max_range,
    }


@dataclass(frozen=True)
class SimulationSummary:
    """What ``sonarcal simulate`` wrote: the log's path, the simulation's counters
    (:class:`~sonarcal.sim.simulator.SimulationStats`, its ``duration`` as ``duration_s``: the
    log's last simulated time, s) and the number of messages written (``simulate --json``:
    :meth:`to_json`)."""

    output: str
    episodes: int
    worlds: int
    collisions: int
    no_echo: int
    too_close: int
    segments: int
    odometry_samples: int
    duration_s: float
    messages: int

    @classmethod
    def of(cls, output: Path, stats: SimulationStats, messages: int) -> SimulationSummary:
        """The summary of a log written to ``output``: ``stats`` frozen, ``messages`` in it."""
        return cls(
            output=str(output),
            episodes=stats.episodes,
            worlds=stats.worlds,
            collisions=stats.collisions,
            no_echo=stats.no_echo,
            too_close=stats.too_close,
            segments=stats.segments,
            odometry_samples=stats.odometry_samples,
            duration_s=stats.duration,
            messages=messages,
        )

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def write_simulation_log(
    path: Path,
    config: SimConfig,
    *,
    episodes: int,
    seed: int = 0,
    force: bool = False,
    progress: ProgressFn = no_progress,
    ring: Ring | None = None,
) -> SimulationSummary:
    """Run sense-and-drive for ``episodes`` and write the log to ``path`` atomically; with
    ``config.mapping.duration > 0`` a mapping drive of that many seconds instead (``episodes``
    is then ignored: one episode per reading). With a ``ring`` every transducer reads at each
    episode's start (:mod:`sonarcal.sim.firing`) and publishes on ``/sonar/<i>`` in frame
    ``sonar_<i>``, its mount on ``/tf_static`` (in a mapping drive the ring fires in turn:
    :mod:`sonarcal.sim.mapping`).

    Returns:
        The log's path, the simulation's counters and the number of messages written.
    """
    stats = SimulationStats()
    mapping = config.mapping.duration > 0
    mounts = None if ring is None else ring.poses
    if mapping:
        episodes = mapping_readings(config)
    world = configured_world(config)
    with (
        atomic_output(Path(path), force=force) as tmp,
        tmp.open("wb") as stream,
        LogWriter(stream) as writer,
    ):
        meta = simulation_metadata(config, seed=seed, episodes=episodes, ring=ring)
        writer.metadata("sonarcal", meta)
        encoder = _EpisodeEncoder(writer, config, ring)
        encoder.write_mounts()
        next_flush = START_TIME_NS + FLUSH_EVERY_NS
        run = (
            run_mapping_drive(config, seed=seed, world=world, ring=mounts)
            if mapping
            else run_simulation(config, episodes=episodes, seed=seed, world=world, ring=mounts)
        )
        for episode in run:
            channels, times, payloads = encoder.episode(episode)
            writer.write_interleaved(channels, times, payloads)
            stats.add(episode)
            if times.max() >= next_flush:
                writer.flush()
                next_flush = int(times.max()) + FLUSH_EVERY_NS
            progress(episode.index + 1, episodes, "")
    return SimulationSummary.of(path, stats, writer.messages_written)
