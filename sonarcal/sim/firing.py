"""A sonar ring firing in turn, as ARIA drives a Pioneer's (``simulate --ring``).

A ring here is its transducers' mounts ``(t, 3)`` on the body (x, y m, heading rad) in firing
order: the rows of a :class:`sonarcal.core.ring.Ring`'s ``poses`` (the simulator imports nothing
of the later stages). What is modelled: the transducers fire one at a time in that order, one
every :data:`FIRING_PERIOD_S` (40 ms: the Pioneer's 25 Hz sonar rate), each with the whole
single-sonar model of :mod:`sonarcal.sim.sonar` at its own mount; in sense-and-drive the robot
rests until the whole ring has fired (the pause is at least one cycle), and the last transducer
fires at the episode's reading time. Not modelled: ARIA's firing of the front and rear banks at
once, its configurable polling sequence, and cross-talk between transducers (the single sonar
has none to inherit).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .config import SonarConfig
from .motion import wrap_angle
from .sonar import read_ranges
from .world import World

FloatArray = NDArray[np.float64]
FIRING_PERIOD_S = 0.04


def ring_pause(pause_s: float, mounts: FloatArray) -> float:
    """The rest (s) before an episode's reading: ``pause_s``, or one firing cycle of the ring of
    ``mounts`` (t, 3) if longer."""
    return max(pause_s, int(mounts.shape[0]) * FIRING_PERIOD_S)


def mounted(poses: FloatArray, mounts: FloatArray) -> FloatArray:
    """(e, t, 3) poses in ``map`` of transducers at ``mounts`` (t, 3) on bodies at ``poses``
    (e, 3)."""
    c, s = np.cos(poses[:, None, 2]), np.sin(poses[:, None, 2])
    mx, my = mounts[None, :, 0], mounts[None, :, 1]
    x = poses[:, None, 0] + c * mx - s * my
    y = poses[:, None, 1] + s * mx + c * my
    return np.stack([x, y, wrap_angle(poses[:, None, 2] + mounts[None, :, 2])], axis=-1)


def fire_ring(
    world: World,
    poses: FloatArray,
    times: FloatArray,
    mounts: FloatArray,
    cfg: SonarConfig,
    *,
    rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray]:
    """Readings of the whole ring from each of the robot's rest poses.

    Args:
        world: the world.
        poses: (e, 3) true body poses in ``map`` (x, y m, yaw rad), at rest.
        times: (e,) s, when the ring's last transducer fires at each pose.
        mounts: (t, 3) the transducers' mounts on the body, in firing order.
        cfg: every transducer's physics.
        rng: the sonar noise stream.

    Returns:
        ``(ranges, fired)``: (e, t) readings in metres (``±inf`` as :func:`read_ranges`) and
        (e, t) the times (s) transducer ``j`` fired, in ring order.
    """
    sensors = mounted(poses, mounts)
    ranges = read_ranges(world, sensors.reshape(-1, 3), cfg, rng=rng).reshape(sensors.shape[:2])
    t = mounts.shape[0]
    lag = (t - 1 - np.arange(t)) * FIRING_PERIOD_S
    return ranges, times[:, None] - lag[None, :]
