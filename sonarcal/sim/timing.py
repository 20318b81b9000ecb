"""The timing of a planned chunk of sense-and-drive episodes, vectorised over the chunk.

:class:`ChunkPlan` is a chunk's true motion before timing (:mod:`.simulator` plans it). Here it
gets its clock: when each reading and each turn or drive ends (:func:`event_times`), every
odometry sample — the events and the odometry clock's ticks inside the phases —
(:func:`sample_times`), the true path at those samples (:func:`true_path`) and the odometry with
its errors (:func:`odometry`). Pure numpy; the only randomness is the odometry noise ``rng``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import motion
from .config import SimConfig
from .firing import ring_pause

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
TICK_GAP = 2.5e-7
"""s: clock ticks closer than this to an event are left out (the event sample stands for them)."""


@dataclass(frozen=True, eq=False)
class ChunkPlan:
    """A chunk's true motion before timing; phases are rows [x0 y0 yaw0 x1 y1 yaw1 ds dyaw dur]."""

    readings: FloatArray  # (e, 3) pose at each reading
    phases: FloatArray  # (p, 9) turns and drives of all episodes, in order
    n_phases: IntArray  # (e,)
    contact_event: IntArray  # (e,) event index of the contact (0 = the reading), -1 none
    contact_base: FloatArray  # (e, 2) NaN where no contact
    contact_map: FloatArray  # (e, 2) NaN where no contact
    segments: IntArray  # (e,) straight segments started


def odometry_ticks(
    phase_start: FloatArray, phase_end: FloatArray, rate: float
) -> tuple[NDArray[np.int64], FloatArray]:
    """The odometry clock's ticks (at ``rate`` Hz) strictly inside every turn and drive phase
    (TICK_GAP from its ends): each tick's phase (n,) and time (n,) s."""
    k_lo = np.floor((phase_start + TICK_GAP) * rate) + 1.0
    k_hi = np.ceil((phase_end - TICK_GAP) * rate) - 1.0
    n_ticks = np.maximum(k_hi - k_lo + 1.0, 0.0).astype(np.int64)
    tick_phase = np.repeat(np.arange(phase_start.shape[0]), n_ticks)
    offset = np.arange(n_ticks.sum()) - np.repeat(np.cumsum(n_ticks) - n_ticks, n_ticks)
    return tick_phase, (k_lo[tick_phase] + offset) / rate


@dataclass(frozen=True, eq=False)
class EventClock:
    """A chunk's events on the global clock: each episode's reading (after its pause), then its
    turns and drives (the plan's phases), episode after episode."""

    times: FloatArray  # (v,) s: the end of every event, in order
    reading_event: IntArray  # (e,) each episode's reading's index in ``times``
    reading_time: FloatArray  # (e,) s
    phase_start: FloatArray  # (p,) s
    phase_end: FloatArray  # (p,) s


@dataclass(frozen=True, eq=False)
class OdometrySamples:
    """A chunk's odometry samples in time order: the readings, every phase's end and the clock's
    ticks inside phases."""

    time: FloatArray  # (n,) s
    previous: FloatArray  # (n,) s: the sample before (the chunk's start time for the first)
    phase: IntArray  # (n,) the phase each sample ends or lies in; -1 a reading
    episode: IntArray  # (n,) the episode each sample belongs to


def event_times(
    cfg: SimConfig, plan: ChunkPlan, *, start_time: float, ring: FloatArray | None
) -> EventClock:
    """When every event of a planned chunk ends, from ``start_time`` s on: a reading after the
    pause (``drive.pause``, or with a ring the ring's), a phase after its duration."""
    n_events = plan.n_phases + 1
    reading_pos = np.cumsum(n_events) - n_events
    is_phase = np.ones(int(n_events.sum()), dtype=bool)
    is_phase[reading_pos] = False
    phase_pos = np.flatnonzero(is_phase)
    durations = np.empty(n_events.sum())
    durations[reading_pos] = cfg.drive.pause if ring is None else ring_pause(cfg.drive.pause, ring)
    durations[phase_pos] = plan.phases[:, 8]
    times = start_time + np.cumsum(durations)
    return EventClock(
        times=times,
        reading_event=reading_pos,
        reading_time=times[reading_pos],
        phase_start=times[phase_pos - 1],
        phase_end=times[phase_pos],
    )


def sample_times(
    plan: ChunkPlan, clock: EventClock, *, start_time: float, rate: float
) -> OdometrySamples:
    """Every odometry sample of the chunk: the readings, the phases' ends and the ticks of the
    odometry clock (``rate`` Hz) inside the phases, sorted by time (stably: events first)."""
    count = plan.readings.shape[0]
    phase_episode = np.repeat(np.arange(count), plan.n_phases)
    tick_phase, tick_time = odometry_ticks(clock.phase_start, clock.phase_end, rate)
    t = np.concatenate([clock.reading_time, clock.phase_end, tick_time])
    ph = np.concatenate([np.full(count, -1), np.arange(plan.phases.shape[0]), tick_phase])
    order = np.argsort(t, kind="stable")
    t, ph = t[order], ph[order]
    episode = np.where(ph >= 0, phase_episode[np.maximum(ph, 0)], 0)
    episode[ph < 0] = np.arange(count)  # readings are in episode order
    previous = np.concatenate([[start_time], t[:-1]])
    return OdometrySamples(time=t, previous=previous, phase=ph, episode=episode)


def true_path(
    plan: ChunkPlan, clock: EventClock, samples: OdometrySamples
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The true body pose (n, 3) at every sample (linear in time within its phase, the reading's
    pose at a reading) and the true travel (n,) m and turn (n,) rad since the sample before (0 at
    a reading: the robot rests)."""
    is_reading = samples.phase < 0
    p = np.maximum(samples.phase, 0)
    span = clock.phase_end[p] - clock.phase_start[p]
    frac = np.where(is_reading, 0.0, (samples.time - clock.phase_start[p]) / span)
    prev_frac = np.where(is_reading, 0.0, (samples.previous - clock.phase_start[p]) / span)
    start, stop = plan.phases[p, 0:3], plan.phases[p, 3:6]
    pose_true = np.where(
        is_reading[:, None], plan.readings[samples.episode], start + frac[:, None] * (stop - start)
    )
    pose_true[:, 2] = motion.wrap_angle(pose_true[:, 2])
    step = frac - prev_frac
    ds = np.where(is_reading, 0.0, plan.phases[p, 6] * step)
    dyaw = np.where(is_reading, 0.0, plan.phases[p, 7] * step)
    return pose_true, ds, dyaw


def odometry(
    cfg: SimConfig,
    samples: OdometrySamples,
    ds: FloatArray,
    dyaw: FloatArray,
    *,
    start: FloatArray,
    rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray]:
    """The odometry of true increments ``ds`` (n,) m, ``dyaw`` (n,) rad: its poses (n, 3)
    dead-reckoned from ``start`` (3,) with the configured errors, and the mean body twist (n, 3)
    (vx m/s, 0, wz rad/s) over each sample's interval (0 at a reading)."""
    ds_odom, dyaw_odom = motion.odometry_increments(ds, dyaw, cfg.odometry, rng=rng)
    pose_odom = motion.dead_reckon(ds_odom, dyaw_odom, start)
    moving = samples.phase >= 0
    dt = samples.time - samples.previous
    twist = np.zeros((samples.time.shape[0], 3))
    twist[moving, 0] = ds_odom[moving] / dt[moving]
    twist[moving, 2] = dyaw_odom[moving] / dt[moving]
    return pose_odom, twist
