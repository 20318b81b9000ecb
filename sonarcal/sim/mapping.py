"""Mapping drives: the robot drives on continuously, as when it maps a building (issue 11).

Not sense-and-drive: the sonar fires at ``mapping.sonar_rate_hz`` (10 Hz) while the robot moves,
and a reactive controller keeps it going for ``mapping.duration`` seconds:

- **probes**: before every step the swept disc is tested straight ahead and 35° to either side
  for ``lookahead`` plus one step of travel (the simulator's exact collision test: a stand-in for
  the bumper-saving proximity sensing of a real robot, not the sonar being mapped);
- **cruise** at ``mapping.speed`` while every probe is free. ``"wander"``: the turn rate is a
  random process (Ornstein–Uhlenbeck, spread ``mapping.wander`` rad/s, 2 s correlation time);
  ``"wall-follow"``: the turn rate steers the free distance on the right (a probe at −90°) to
  ``mapping.wall_distance``, turning right to find a wall when there is none;
- **turn away** in place at ``mapping.turn_rate`` towards the freer side when the ahead probe is
  blocked, until all three are free again; a blocked side probe alone makes it veer away while
  driving on;
- a step's travel is the chord of its arc (heading at mid-step, the odometry's model), tested for
  contact: a **bump** stops the robot at the contact (a contact event, as in sense-and-drive) and
  it turns away. With the defaults a bump is rare (tests/test_sim_mapping.py).

Each reading is one :class:`~sonarcal.sim.simulator.Episode`: the reading at its pose, then the
odometry samples up to the next reading (a contact adds one at its time). Odometry is sampled at
every reading and contact; its errors are the simulator's (``odometry``). Randomness: one
:class:`numpy.random.SeedSequence` spawned into the five streams of sense-and-drive (worlds, start
poses, paths, sonar noise, odometry noise), so the same seed gives the same drive.

With a sonar ring (``simulate --ring R --mapping S``), the path is the one sonar's (the same seed
drives the same path: the controller never looks at the sonar) and the ring fires as ARIA cycles
it: one transducer every :data:`~sonarcal.sim.firing.FIRING_PERIOD_S` (25 Hz), in ring order,
from the first step on, each at the true pose the robot has at that instant (the step's chord and
turn interpolated linearly in time). An episode is then one control step: its odometry samples and
the 2–3 readings fired before the next step (``ring_ranges``, ``ring_times``,
``ring_fired``); odometry stays at the control rate.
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
from .firing import FIRING_PERIOD_S
from .simulator import Episode
from .world import World, random_world, require_world, sample_free_pose

FloatArray = NDArray[np.float64]
PROBE_ANGLE = math.radians(35.0)
"""rad: the side probes' angle from the heading."""
WANDER_TIME = 2.0
"""s: correlation time of the wander turn rate."""
SONAR_CHUNK = 1024
"""readings whose ranges are computed together."""


def mapping_readings(config: SimConfig) -> int:
    """How many readings a mapping drive of ``config.mapping.duration`` takes."""
    return math.floor(config.mapping.duration * config.mapping.sonar_rate_hz + 1e-9)


class _Controller:
    """The reactive wander / wall-follow controller (true geometry only)."""

    def __init__(self, config: SimConfig, world: World, rng: np.random.Generator) -> None:
        self.cfg = config.mapping
        self.radius = config.robot.radius
        self.world = world
        self.rng = rng
        self.dt = 1.0 / self.cfg.sonar_rate_hz
        self.turning = 0.0  # +1 left, -1 right, 0 cruising
        self.wander = 0.0

    def _probe(self, pose: FloatArray, angles: FloatArray, length: float) -> FloatArray:
        yaw = pose[2] + angles
        dirs = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
        starts = np.repeat(pose[None, :2], angles.shape[0], axis=0)
        dist, _ = geometry.swept_disc_contact(
            starts, dirs, np.full(angles.shape[0], length), self.radius, self.world.table
        )
        return dist

    def command(self, pose: FloatArray) -> tuple[float, float]:
        """``(v, ω)`` m/s, rad/s for the next step from the true ``pose`` (3,)."""
        c = self.cfg
        step = c.speed * self.dt
        reach = c.lookahead + step
        wall = c.style == "wall-follow"
        angles = [0.0, PROBE_ANGLE, -PROBE_ANGLE] + ([-math.pi / 2] if wall else [])
        lengths = self._probe(pose, np.array(angles), max(reach, 2.0 * c.wall_distance))
        ahead, left, right = (float(v) for v in lengths[:3])
        blocked = [d < reach for d in (ahead, left, right)]
        z = float(self.rng.standard_normal())  # one draw a step, whatever the branch
        if self.turning:
            if not any(blocked):
                self.turning = 0.0
            else:
                return 0.0, self.turning * c.turn_rate
        if blocked[0]:
            if blocked[1] != blocked[2]:
                self.turning = -1.0 if blocked[1] else 1.0
            elif left != right:
                self.turning = 1.0 if left > right else -1.0
            else:
                self.turning = 1.0 if z >= 0.0 else -1.0
            return 0.0, self.turning * c.turn_rate
        if blocked[1] or blocked[2]:  # veer away from a side obstacle, slowly
            return 0.5 * c.speed, (-1.0 if blocked[1] else 1.0) * c.turn_rate
        if wall:
            side = min(float(lengths[3]), 2.0 * c.wall_distance)
            error = float(np.clip(side - c.wall_distance, -0.5, 0.5))
            return c.speed, float(np.clip(-2.0 * error, -c.turn_rate, c.turn_rate))
        decay = math.exp(-self.dt / WANDER_TIME)
        self.wander = decay * self.wander + c.wander * math.sqrt(1.0 - decay * decay) * z
        return c.speed, float(np.clip(self.wander, -c.turn_rate, c.turn_rate))


@dataclass(frozen=True)
class _TrueMotion:
    """A drive's true motion: samples at every reading and contact (s,) and the contacts."""

    time_s: FloatArray  # (s,) s
    pose: FloatArray  # (s, 3) true body poses
    ds: FloatArray  # (s,) m travelled since the previous sample
    dyaw: FloatArray  # (s,) rad turned since the previous sample
    step: NDArray[np.int64]  # (s,) the control step (reading) each sample belongs to
    contacts: dict[int, tuple[float, FloatArray, FloatArray]]  # step -> (time, pose, point)


def run_mapping_drive(
    config: SimConfig,
    *,
    seed: int | np.random.SeedSequence | None = 0,
    world: World | None = None,
    ring: FloatArray | None = None,
) -> Iterator[Episode]:
    """Simulate a mapping drive of ``config.mapping.duration`` seconds, one Episode a reading
    (with a ``ring``: one a control step).

    Args:
        config: the simulator configuration (``mapping`` and the robot, sonar, odometry).
        seed: an int, a SeedSequence, or None for fresh entropy.
        world: the world (required when ``config.world.file`` names one:
            :func:`~sonarcal.sim.files.configured_world`); None: one random world.
        ring: (t, 3) a ring's transducer mounts in firing order (a ``Ring``'s ``poses``): the
            ring fires in turn at 25 Hz instead of the one sonar at ``mapping.sonar_rate_hz``.

    Raises:
        InputError: a zero duration, a world file named but no world given, a world without
            room for the robot, a ring with steps faster than its firing period.
    """
    n = _check_drive(config, ring)
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    world_rng, pose_rng, path_rng, sonar_rng, odom_rng = (
        np.random.default_rng(s) for s in ss.spawn(5)
    )
    require_world(config.world, world)
    if world is None:
        world = random_world(config.world, rng=world_rng)
    radius = config.robot.radius
    pose = sample_free_pose(world, radius, rng=pose_rng, clearance=config.drive.clearance)
    control = _Controller(config, world, path_rng)
    true = _drive(control, pose, n)
    pose_odom, twist = _odometry(true, config, control.dt, odom_rng)
    first = np.searchsorted(true.step, np.arange(n))
    firings = _firings(true, first, config, ring=ring, duration=n * control.dt)
    ranges = _read(world, firings.sensor_true, config, sonar_rng)
    yield from _episodes(
        true,
        firings,
        first=first,
        ranges=ranges,
        pose_odom=pose_odom,
        twist=twist,
        world=world,
        radius=radius,
    )


@dataclass(frozen=True, eq=False)
class _Firings:
    """A drive's sonar readings before their ranges: when, which transducer, from where."""

    time_s: FloatArray  # (m,) s
    fired: NDArray[np.int64] | None  # (m,) the ring's transducer rows; None: the one sonar
    sensor_true: FloatArray  # (m, 3) true sensor poses


def _firings(
    true: _TrueMotion,
    first: NDArray[np.int64],
    config: SimConfig,
    *,
    ring: FloatArray | None,
    duration: float,
) -> _Firings:
    """The readings of a drive whose steps start at samples ``first`` (n,): the one sonar's at
    every step's start, or a ring's firing in turn over ``duration`` s (:func:`_ring_firings`)."""
    if ring is None:
        sensor_true = motion.compose(true.pose[first], np.asarray(config.sonar.mount))
        return _Firings(true.time_s[first], None, sensor_true)
    return _Firings(*_ring_firings(true.time_s, true.pose, ring, duration))


def _episodes(
    true: _TrueMotion,
    firings: _Firings,
    *,
    first: NDArray[np.int64],
    ranges: FloatArray,
    pose_odom: FloatArray,
    twist: FloatArray,
    world: World,
    radius: float,
) -> Iterator[Episode]:
    """One Episode a control step (steps start at samples ``first`` (n,)): its samples up to the
    next step, its contact, and its reading (``ranges`` (m,) m of ``firings``): the one sonar's,
    or the ring's firings before the next step."""
    time_s, pose_true, sensor_true = true.time_s, true.pose, firings.sensor_true
    for arr in (time_s, pose_odom, twist, pose_true, sensor_true, ranges):
        arr.setflags(write=False)
    bounds = np.append(first, time_s.shape[0])
    step_start = np.append(time_s[first], math.inf)
    in_step = np.searchsorted(firings.time_s, step_start, side="left")
    for k in range(first.shape[0]):
        sl = slice(int(bounds[k]), int(bounds[k + 1]))
        contact = true.contacts.get(k)
        base = None
        if contact is not None:
            base = motion.contact_in_base(contact[2], contact[1], radius)
        ring_part: dict[str, Any] = {}
        if firings.fired is None:
            reading = k
        else:
            shot = slice(int(in_step[k]), int(in_step[k + 1]))
            reading = shot.start
            ring_part = {
                "ring_ranges": ranges[shot],
                "ring_times": firings.time_s[shot],
                "ring_fired": firings.fired[shot],
            }
        yield Episode(
            index=k,
            world=world if k == 0 else None,
            reading_time=float(time_s[sl.start]),
            reading_range=float(ranges[reading]),
            motion_time=time_s[sl],
            pose_odom=pose_odom[sl],
            twist_base=twist[sl],
            pose_true=pose_true[sl],
            contact_time=None if contact is None else contact[0],
            contact_base=base,
            sensor_pose_true=sensor_true[reading],
            segments=1,
            contact_map=None if contact is None else contact[2],
            **ring_part,
        )


def _odometry(
    true: _TrueMotion, config: SimConfig, dt: float, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """(s, 3) odometry poses dead-reckoned from the noisy increments, and (s, 3) the body twist
    (vx m/s, 0, wz rad/s) over each sample's interval."""
    ds_odom, dyaw_odom = motion.odometry_increments(true.ds, true.dyaw, config.odometry, rng=rng)
    pose_odom = motion.dead_reckon(ds_odom, dyaw_odom, np.zeros(3))
    gap = np.diff(true.time_s, prepend=true.time_s[0] - dt)
    twist = np.zeros((true.time_s.shape[0], 3))
    twist[1:, 0] = ds_odom[1:] / gap[1:]
    twist[1:, 2] = dyaw_odom[1:] / gap[1:]
    return pose_odom, twist


def _check_drive(config: SimConfig, ring: FloatArray | None) -> int:
    """The drive's number of readings (control steps); InputError for a drive that cannot run."""
    n = mapping_readings(config)
    if n < 1:
        raise InputError(
            "a mapping drive needs mapping.duration ≥ 1 / sonar rate, "
            f"got {config.mapping.duration}"
        )
    if ring is not None and config.mapping.sonar_rate_hz * FIRING_PERIOD_S > 1.0:
        raise InputError(
            f"a ring fires one transducer every {FIRING_PERIOD_S * 1e3:.0f} ms: "
            f"mapping.sonar_rate_hz must be ≤ {1.0 / FIRING_PERIOD_S:.0f} with --ring"
        )
    return n


def _drive(control: _Controller, pose: FloatArray, n: int) -> _TrueMotion:
    """The true motion of ``n`` control steps from ``pose``: a sample at each step's start
    (its reading) and at each contact; a contact stops the step where the swept disc touches."""
    dt, radius, table = control.dt, control.radius, control.world.table
    times, poses, ds, dyaw, step_of = [], [], [], [], []
    contacts: dict[int, tuple[float, FloatArray, FloatArray]] = {}
    t = dt
    for k in range(n):
        times.append(t)
        poses.append(pose.copy())
        step_of.append(k)
        if k == 0:
            ds.append(0.0)
            dyaw.append(0.0)
        if k == n - 1:
            break
        v, w = control.command(pose)
        length, turn = v * dt, w * dt
        mid = pose[2] + 0.5 * turn
        heading = np.array([math.cos(mid), math.sin(mid)])
        frac = 1.0
        if length > 0.0:
            dist, point = geometry.swept_disc_contact(
                pose[None, :2], heading[None], np.array([length]), radius, table
            )
            if np.isfinite(dist[0]):
                frac = float(dist[0]) / length
                stop = np.array([*(pose[:2] + dist[0] * heading), pose[2] + frac * turn])
                stop[2] = float(motion.wrap_angle(np.asarray(stop[2])))
                if frac > 0.0:
                    times.append(t + frac * dt)
                    poses.append(stop.copy())
                    step_of.append(k)
                    ds.append(frac * length)
                    dyaw.append(frac * turn)
                contacts[k] = (t + frac * dt, stop.copy(), point[0].copy())
                control.turning = 0.0  # decide afresh from the contact
        if frac < 1.0:
            pose = contacts[k][1]
            ds.append(0.0 if frac > 0.0 else frac * length)
            dyaw.append(0.0 if frac > 0.0 else frac * turn)
        else:
            pose = np.array([*(pose[:2] + length * heading), 0.0])
            pose[2] = float(motion.wrap_angle(np.asarray(poses[-1][2] + turn)))
            ds.append(length)
            dyaw.append(turn)
        t = (k + 2) * dt
    return _TrueMotion(
        np.array(times), np.array(poses), np.array(ds), np.array(dyaw), np.array(step_of), contacts
    )


def _read(
    world: World, sensors: FloatArray, config: SimConfig, rng: np.random.Generator
) -> FloatArray:
    """(m,) ranges (m) of sonars at ``sensors`` (m, 3), in chunks."""
    return np.concatenate(
        [
            sonar.read_ranges(world, sensors[i : i + SONAR_CHUNK], config.sonar, rng=rng)
            for i in range(0, sensors.shape[0], SONAR_CHUNK)
        ]
    )


def _ring_firings(
    time_s: FloatArray, pose_true: FloatArray, mounts: FloatArray, duration: float
) -> tuple[FloatArray, NDArray[np.int64], FloatArray]:
    """The ring's firings over a drive whose true path is ``pose_true`` (s, 3) at ``time_s``
    (s,): one every ``FIRING_PERIOD_S`` from ``time_s[0]`` for ``duration`` s, transducer
    ``j mod t`` of ``mounts`` (t, 3). Returns their times (m,) s, transducer rows (m,) and
    true sensor poses (m, 3) (the path interpolated linearly in time, the yaw unwrapped)."""
    count = math.floor(duration / FIRING_PERIOD_S + 1e-9)
    times = time_s[0] + FIRING_PERIOD_S * np.arange(count)
    fired = np.arange(count, dtype=np.int64) % mounts.shape[0]
    yaw = np.unwrap(pose_true[:, 2])
    body = np.stack(
        [np.interp(times, time_s, pose_true[:, i]) for i in (0, 1)]
        + [motion.wrap_angle(np.interp(times, time_s, yaw))],
        axis=1,
    )
    return times, fired, motion.compose(body, mounts[fired])
