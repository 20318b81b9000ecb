"""Sense-and-drive (SPEC "simulate"): a reading, then random turns and straight drives until a bump.

Each episode: the robot rests ``drive.pause`` s, takes one sonar reading at rest (or, with a ring,
the whole ring's: :mod:`sonarcal.sim.firing`), then drives up to
``drive.segments`` segments, each a turn in place by a uniformly random angle in [-π, π) followed
by a straight drive of uniformly random length, and stops at the first collision. After a
collision, ``drive.after_collision = "relocate"`` carries the robot to a random free pose (the true
pose jumps, odometry sees nothing); ``"reverse"`` backs it off ``reverse_distance`` straight back
(odometry sees it; the back-off stops 1 mm short of anything behind). Without a collision the next
episode starts where this one ended. A new random world (and a random free pose in it) comes every
``world.world_every`` episodes, unless a fixed world is given.

Odometry is sampled on a global clock at ``drive.odom_rate_hz`` while moving, plus exactly at every
event: the reading, the end of every turn and drive, the contact. Episodes are computed in chunks
of up to 256 with every per-sample step vectorised over the chunk; only collision checking runs
episode by episode (vectorised over the episode's segments and the world's segments).

Randomness: one :class:`numpy.random.SeedSequence` spawned into five streams: worlds, start poses,
paths, sonar noise, odometry noise. Draws are made chunk by chunk in episode order, so a shorter
run with the same seed is exactly a prefix of a longer one.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from . import geometry, motion, sonar
from .config import SimConfig
from .firing import fire_ring
from .timing import (
    ChunkPlan,
    event_times,
    odometry,
    sample_times,
    true_path,
)
from .world import World, random_world, require_world, sample_free_pose, sample_free_poses

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

MIN_DT = 1e-6
"""s: turns and drives shorter than this are dropped (keeps sample times strictly increasing)."""
BACKOFF_MARGIN = 1e-3
"""m: a reverse back-off stops this far short of whatever is behind."""
CHUNK = 256
"""Episodes computed together (memory bound; draws are made per chunk)."""
WINDOW = 8
"""Episodes whose paths are tested as one polyline while none of them collides."""


@dataclass(frozen=True, eq=False)
class Episode:
    """One reading and the motion after it, as the log writer needs them.

    In ``reverse`` mode a colliding episode's arrays go on after ``contact_time`` with the back-off
    (so ``contact_time`` is then not the last sample). ``twist_base[k]`` is the mean velocity the
    odometry measured over ``(motion_time[k-1], motion_time[k]]`` (0 at the reading, at rest).
    With a ring (:mod:`sonarcal.sim.firing`), ``ring_ranges`` (t,) m and ``ring_times`` (t,) s are
    every transducer's reading in firing order, and ``reading_range`` and ``sensor_pose_true`` are
    the first transducer's; ``ring_fired`` (t,) says which of the ring's transducers (rows of its
    mounts) fired them, None for the whole ring in order (a mapping drive's step fires a few).
    """

    index: int
    world: World | None
    reading_time: float
    reading_range: float
    motion_time: FloatArray
    pose_odom: FloatArray
    twist_base: FloatArray
    pose_true: FloatArray
    contact_time: float | None
    contact_base: FloatArray | None
    sensor_pose_true: FloatArray
    segments: int
    contact_map: FloatArray | None = None
    ring_ranges: FloatArray | None = None
    ring_times: FloatArray | None = None
    ring_fired: IntArray | None = None


@dataclass
class SimulationStats:
    """Counters over the episodes seen (for the summary of ``sonarcal simulate``)."""

    episodes: int = 0
    worlds: int = 0
    collisions: int = 0
    no_echo: int = 0
    too_close: int = 0
    segments: int = 0
    odometry_samples: int = 0
    duration: float = 0.0

    def add(self, episode: Episode) -> None:
        """Count one episode."""
        self.episodes += 1
        self.worlds += episode.world is not None
        self.collisions += episode.contact_time is not None
        ranges = np.atleast_1d(
            episode.reading_range if episode.ring_ranges is None else episode.ring_ranges
        )
        self.no_echo += int(np.count_nonzero(ranges == math.inf))
        self.too_close += int(np.count_nonzero(ranges == -math.inf))
        self.segments += episode.segments
        self.odometry_samples += int(episode.motion_time.shape[0])
        self.duration = float(episode.motion_time[-1])

    def to_dict(self) -> dict[str, Any]:
        """The counters as JSON-able data."""
        return {
            "episodes": self.episodes,
            "worlds": self.worlds,
            "collisions": self.collisions,
            "no_echo": self.no_echo,
            "too_close": self.too_close,
            "segments": self.segments,
            "odometry_samples": self.odometry_samples,
            "duration_s": self.duration,
        }


@dataclass
class _State:
    time: float
    odom: FloatArray
    pose: FloatArray


def run_simulation(
    config: SimConfig,
    *,
    episodes: int,
    seed: int | np.random.SeedSequence | None = 0,
    world: World | None = None,
    ring: FloatArray | None = None,
) -> Iterator[Episode]:
    """Simulate ``episodes`` sense-and-drive episodes, yielding them in time order.

    Args:
        config: the simulator configuration.
        episodes: how many (≥ 0).
        seed: an int, a SeedSequence, or None for fresh entropy. To record an unseeded run, make
            ``ss = SeedSequence()`` yourself and pass ``ss.entropy``: that reproduces it.
        world: a fixed world for every episode (required when ``config.world.file`` names one:
            :func:`~sonarcal.sim.files.configured_world`); None: a new random world every
            ``config.world.world_every`` episodes.
        ring: (t, 3) a ring's transducer mounts in firing order (a ``Ring``'s ``poses``): read
            the whole ring at every episode's start instead of the one sonar
            (:mod:`sonarcal.sim.firing`); the sonar noise stream then draws for every transducer.

    Raises:
        InputError: a negative episode count, a world file named but no world given, or a world
            without room for the robot.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 0:
        raise InputError(f"episodes must be a non-negative integer, got {episodes!r}")
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    world_rng, pose_rng, path_rng, sonar_rng, odom_rng = (
        np.random.default_rng(s) for s in ss.spawn(5)
    )
    require_world(config.world, world)
    every = episodes if world is not None else config.world.world_every
    state = _State(time=0.0, odom=np.zeros(3), pose=np.zeros(3))
    for w_start in range(0, episodes, max(every, 1)):
        current = world if world is not None else random_world(config.world, rng=world_rng)
        state.pose = sample_free_pose(
            current, config.robot.radius, rng=pose_rng, clearance=config.drive.clearance
        )
        w_end = min(w_start + every, episodes)
        for c_start in range(w_start, w_end, CHUNK):
            count = min(CHUNK, w_end - c_start)
            plan = _plan_chunk(config, current, state, count, path_rng=path_rng, pose_rng=pose_rng)
            yield from _time_chunk(
                config,
                current,
                state,
                plan,
                first_index=c_start,
                new_world=c_start == w_start,
                sonar_rng=sonar_rng,
                odom_rng=odom_rng,
                ring=ring,
            )


def _polylines(
    world: World, starts: FloatArray, turns: FloatArray, lengths: FloatArray, radius: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Collision test of k polylines of n turn-then-drive segments each, all at once.

    Args:
        starts: (k, 3) poses; turns, lengths: (k, n) rad and m.

    Returns:
        ``(dist, contact, yaws, origins)``: (k, n) travel to contact in each segment (inf none);
        (k, n, 2) contact points; (k, n) heading of each drive; (k, n, 2) start of each drive.
    """
    k, n = turns.shape
    yaws = starts[:, 2:3] + np.cumsum(turns, axis=1)
    dirs = np.empty((k, n, 2))
    dirs[..., 0], dirs[..., 1] = np.cos(yaws), np.sin(yaws)
    steps = lengths[..., None] * dirs
    origins = starts[:, None, :2] + np.cumsum(steps, axis=1) - steps
    dist, contact = geometry.swept_disc_contact(
        origins.reshape(-1, 2), dirs.reshape(-1, 2), lengths.reshape(-1), radius, world.table
    )
    return dist.reshape(k, n), contact.reshape(k, n, 2), yaws, origins


def _draw_segments(
    cfg: SimConfig, count: int, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """The random paths of ``count`` episodes: each segment's turn (rad, uniform in ±π; the
    first 0 with probability ``drive.straight_first``) and length (m, uniform), (count, segments)
    each; turns and lengths too short to take ``MIN_DT`` are 0."""
    drv = cfg.drive
    u = rng.random((count, drv.segments, 2))
    turns = (2.0 * u[..., 0] - 1.0) * math.pi
    turns[np.abs(turns) < cfg.robot.turn_rate * MIN_DT] = 0.0
    if drv.straight_first > 0.0:  # drawn only then: the default keeps its random stream
        turns[rng.random(count) < drv.straight_first, 0] = 0.0
    lengths = drv.segment_length_min + (drv.segment_length_max - drv.segment_length_min) * u[..., 1]
    lengths[lengths < cfg.robot.speed * MIN_DT] = 0.0
    return turns, lengths


@dataclass(frozen=True, eq=False)
class _Outcomes:
    """How each of a chunk's ``count`` episodes went, filled in order by :func:`_plan_chunk`.

    Attributes:
        start: (count, 3) start poses, m and rad; used: (count,) segments driven (the last one
            cut short by a collision); hit_at: (count,) travel in the colliding segment, m (inf:
            none); contact: (count, 2) contact points, m (NaN: none); back: (count,) back-off, m.
    """

    start: FloatArray
    used: IntArray
    hit_at: FloatArray
    contact: FloatArray
    back: FloatArray

    @classmethod
    def empty(cls, count: int, segments: int) -> _Outcomes:
        return cls(
            np.empty((count, 3)),
            np.full(count, segments, dtype=np.int64),
            np.full(count, np.inf),
            np.full((count, 2), np.nan),
            np.zeros(count),
        )

    def collide(self, episode: int, segment: int, travel: float, point: FloatArray) -> None:
        """Episode ``episode`` ends in a collision ``travel`` m into its ``segment`` (0-based)."""
        self.used[episode] = segment + 1
        self.hit_at[episode] = travel
        self.contact[episode] = point


def _plan_chunk(
    cfg: SimConfig,
    world: World,
    state: _State,
    count: int,
    *,
    path_rng: np.random.Generator,
    pose_rng: np.random.Generator,
) -> ChunkPlan:
    """True motion of ``count`` episodes.

    Collisions make episodes depend on one another, so the start poses are found in order, but
    in few vectorised tests: the episodes after a collision start at pre-drawn random poses
    (relocate) and are all tested at once up front; runs of episodes without a collision are
    tested as one long polyline of up to ``WINDOW`` episodes.
    """
    radius, n_seg = cfg.robot.radius, cfg.drive.segments
    turns, lengths = _draw_segments(cfg, count, path_rng)
    relocate = cfg.drive.after_collision == "relocate"
    pool = (
        sample_free_poses(world, radius, CHUNK, rng=pose_rng, clearance=cfg.drive.clearance)
        if relocate
        else np.zeros((0, 3))
    )
    went = _Outcomes.empty(count, n_seg)
    if relocate and count > 1:  # every episode as if its predecessor had collided
        spec = _polylines(world, pool[: count - 1], turns[1:], lengths[1:], radius)
    pose, e = state.pose, 0
    while e < count:
        if relocate and e > 0 and np.isfinite(went.hit_at[e - 1]):
            dist, cont, yaws, origins = (a[e - 1] for a in spec)
            went.start[e] = pool[e - 1]
            seg_of = np.zeros(n_seg, dtype=np.int64)
        else:
            w = min(WINDOW, count - e)
            dist, cont, yaws, origins = _window_polyline(
                world,
                pose,
                turns[e : e + w],
                lengths[e : e + w],
                radius,
                start=went.start[e : e + w],
            )
            seg_of = np.repeat(np.arange(w), n_seg)
        hits = np.flatnonzero(np.isfinite(dist))
        if not hits.size:  # the whole polyline is free
            done = int(seg_of[-1]) + 1
            pose = _polyline_end(origins[-1], yaws[-1], lengths[e + done - 1, -1])
            e += done
            continue
        g = int(hits[0])
        c = e + int(seg_of[g])
        went.collide(c, g - int(seg_of[g]) * n_seg, dist[g], cont[g])
        heading = np.array([math.cos(yaws[g]), math.sin(yaws[g])])
        stop = np.array([*(origins[g] + dist[g] * heading), yaws[g]])
        if not relocate:
            went.back[c] = _back_off(cfg, world, stop)
            pose = np.array(
                [*(stop[:2] - went.back[c] * heading), float(motion.wrap_angle(yaws[g]))]
            )
        e = c + 1
    state.pose = pool[count - 1] if relocate and np.isfinite(went.hit_at[-1]) else pose
    return _assemble(cfg, went, turns, lengths)


def _window_polyline(
    world: World,
    pose: FloatArray,
    turns: FloatArray,
    lengths: FloatArray,
    radius: float,
    *,
    start: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The episodes ``turns``/``lengths`` (w, segments) driven on from ``pose`` as one polyline
    (``_polylines``' per-segment arrays); ``start`` (w, 3) gets each episode's start pose."""
    dist, cont, yaws, origins = (
        a[0]
        for a in _polylines(world, pose[None], turns.reshape(1, -1), lengths.reshape(1, -1), radius)
    )
    n_seg = turns.shape[1]
    for j in range(turns.shape[0]):
        i = j * n_seg
        start[j] = (origins[i, 0], origins[i, 1], yaws[i] - turns[j, 0])
    return dist, cont, yaws, origins


def _polyline_end(origin: FloatArray, yaw: float, length: float) -> FloatArray:
    """(3,) the pose after the last segment (from ``origin`` heading ``yaw``, ``length`` m)."""
    pose = np.array([origin[0], origin[1], 0.0])
    pose[:2] += length * np.array([math.cos(yaw), math.sin(yaw)])
    pose[2] = float(motion.wrap_angle(np.asarray(yaw)))
    return pose


def _back_off(cfg: SimConfig, world: World, stop: FloatArray) -> float:
    """How far to back straight off from ``stop`` (reverse mode), short of whatever is behind."""
    behind = -np.array([[math.cos(stop[2]), math.sin(stop[2])]])
    want = cfg.drive.reverse_distance
    free, _ = geometry.swept_disc_contact(
        stop[None, :2], behind, np.array([want]), cfg.robot.radius, world.table
    )
    dist = want if not np.isfinite(free[0]) else max(float(free[0]) - BACKOFF_MARGIN, 0.0)
    return dist if dist >= cfg.robot.speed * MIN_DT else 0.0


def _assemble(cfg: SimConfig, went: _Outcomes, turns: FloatArray, lengths: FloatArray) -> ChunkPlan:
    """The phases of every episode from its start pose and outcome, vectorised over the chunk
    (``turns``, ``lengths``: (count, segments) rad and m)."""
    start, used, hit_at, contact, back = went.start, went.used, went.hit_at, went.contact, went.back
    count, n_seg = turns.shape
    speed, turn_rate, radius = cfg.robot.speed, cfg.robot.turn_rate, cfg.robot.radius
    collided = np.isfinite(hit_at)
    active = np.arange(n_seg)[None, :] < used[:, None]
    turn = np.where(active, turns, 0.0)
    length = np.where(active, lengths, 0.0)
    last = (np.arange(n_seg)[None, :] == (used - 1)[:, None]) & collided[:, None]
    truncated = np.where(hit_at >= speed * MIN_DT, hit_at, 0.0)
    length = np.where(last, truncated[:, None], length)
    yaws = start[:, 2:3] + np.cumsum(turn, axis=1)
    cos, sin = np.cos(yaws), np.sin(yaws)
    sx = start[:, 0:1] + np.cumsum(length * cos, axis=1) - length * cos
    sy = start[:, 1:2] + np.cumsum(length * sin, axis=1) - length * sin
    rows = np.zeros((count, 2 * n_seg + 1, 9))
    rot, drv = rows[:, 0 : 2 * n_seg : 2], rows[:, 1 : 2 * n_seg : 2]
    rot[..., 0], rot[..., 1], rot[..., 2] = sx, sy, yaws - turn
    rot[..., 3], rot[..., 4], rot[..., 5] = sx, sy, yaws
    rot[..., 7], rot[..., 8] = turn, np.abs(turn) / turn_rate
    drv[..., 0], drv[..., 1], drv[..., 2] = sx, sy, yaws
    drv[..., 3], drv[..., 4], drv[..., 5] = sx + length * cos, sy + length * sin, yaws
    drv[..., 6], drv[..., 8] = length, length / speed
    k = np.maximum(used - 1, 0)
    idx = np.arange(count)
    stop = np.stack([drv[idx, k, 3], drv[idx, k, 4], drv[idx, k, 5]], axis=1)
    heading = np.stack([cos[idx, k], sin[idx, k]], axis=1)
    bk = rows[:, -1]
    bk[:, 0:3] = stop
    bk[:, 3:5] = stop[:, :2] - back[:, None] * heading
    bk[:, 5] = stop[:, 2]
    bk[:, 6], bk[:, 8] = -back, back / speed
    keep = rows[..., 8] > 0.0
    # the contact in base_link: rotate into the robot's frame, then put exactly on the perimeter
    rel = contact - stop[:, :2]
    c, s = np.cos(stop[:, 2]), np.sin(stop[:, 2])
    base = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        base *= radius / np.hypot(base[:, 0], base[:, 1])[:, None]
    return ChunkPlan(
        readings=start,
        phases=rows[keep],
        n_phases=keep.sum(axis=1),
        contact_event=np.where(collided, keep[:, : 2 * n_seg].sum(axis=1), -1),
        contact_base=base,
        contact_map=contact,
        segments=used,
    )


def _read_chunk(
    cfg: SimConfig,
    world: World,
    readings: FloatArray,
    reading_time: FloatArray,
    *,
    ring: FloatArray | None,
    rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
    """A chunk's readings at the true body poses ``readings`` (n, 3), all at once: the first
    sensor's true poses (n, 3), its ranges (n,) m, and with a ring every transducer's ranges and
    times (n, t)."""
    if ring is None:
        sensor_true = motion.compose(readings, np.asarray(cfg.sonar.mount))
        return sensor_true, sonar.read_ranges(world, sensor_true, cfg.sonar, rng=rng), None, None
    sensor_true = motion.compose(readings, ring[0])
    ring_ranges, ring_times = fire_ring(world, readings, reading_time, ring, cfg.sonar, rng=rng)
    return sensor_true, ring_ranges[:, 0], ring_ranges, ring_times


def _time_chunk(
    cfg: SimConfig,
    world: World,
    state: _State,
    plan: ChunkPlan,
    *,
    first_index: int,
    new_world: bool,
    sonar_rng: np.random.Generator,
    odom_rng: np.random.Generator,
    ring: FloatArray | None = None,
) -> Iterator[Episode]:
    """Times, odometry samples, odometry errors and readings of a planned chunk, all vectorised;
    ``state`` moves on to the chunk's end."""
    clock = event_times(cfg, plan, start_time=state.time, ring=ring)
    samples = sample_times(plan, clock, start_time=state.time, rate=cfg.drive.odom_rate_hz)
    pose_true, ds, dyaw = true_path(plan, clock, samples)
    pose_odom, twist = odometry(cfg, samples, ds, dyaw, start=state.odom, rng=odom_rng)
    sensor_true, ranges, ring_ranges, ring_times = _read_chunk(
        cfg, world, plan.readings, clock.reading_time, ring=ring, rng=sonar_rng
    )
    for arr in (samples.time, pose_odom, twist, pose_true, sensor_true):
        arr.setflags(write=False)
    state.time = float(samples.time[-1])
    state.odom = pose_odom[-1].copy()
    count = plan.readings.shape[0]
    bounds = np.concatenate([[0], np.cumsum(np.bincount(samples.episode, minlength=count))])
    for e in range(count):
        sl = slice(int(bounds[e]), int(bounds[e + 1]))
        ce = int(plan.contact_event[e])
        yield Episode(
            index=first_index + e,
            world=world if (new_world and e == 0) else None,
            reading_time=float(clock.reading_time[e]),
            reading_range=float(ranges[e]),
            motion_time=samples.time[sl],
            pose_odom=pose_odom[sl],
            twist_base=twist[sl],
            pose_true=pose_true[sl],
            contact_time=float(clock.times[clock.reading_event[e] + ce]) if ce >= 0 else None,
            contact_base=plan.contact_base[e] if ce >= 0 else None,
            sensor_pose_true=sensor_true[e],
            segments=int(plan.segments[e]),
            contact_map=plan.contact_map[e] if ce >= 0 else None,
            ring_ranges=None if ring_ranges is None else ring_ranges[e],
            ring_times=None if ring_times is None else ring_times[e],
        )
