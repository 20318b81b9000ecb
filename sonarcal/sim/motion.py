"""The disc robot's motion (turn in place, drive straight, exact collision) and its odometry.

True motion is exact: rotation leaves the centre where it is, a straight drive stops at the first
contact of the swept disc with a segment, and the touch sensor reports where on the perimeter it
touched. Odometry dead-reckons from wheel increments ``(Δs, Δψ)`` with systematic errors (distance
and rotation scale, curvature while driving straight) and random-walk noise whose variance grows
with distance driven and angle turned, so it drifts from the truth like a real robot's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import geometry
from .config import OdometryConfig
from .world import World

FloatArray = NDArray[np.float64]


def wrap_angle(angle: FloatArray) -> FloatArray:
    """Angles (rad) wrapped to [-π, π)."""
    return np.asarray((np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi)


def to_base(point_map: FloatArray, pose: FloatArray) -> FloatArray:
    """A (2,) point in ``map`` expressed in ``base_link`` of a (3,) pose x, y, yaw."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = point_map[0] - pose[0], point_map[1] - pose[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy])


def compose(pose: FloatArray, offset: FloatArray) -> FloatArray:
    """(..., 3) poses followed by (3,) or (..., 3) offsets in their own frame (e.g. the sonar
    mount)."""
    pose = np.asarray(pose, dtype=np.float64)
    offset = np.asarray(offset, dtype=np.float64)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    x = pose[..., 0] + c * offset[..., 0] - s * offset[..., 1]
    y = pose[..., 1] + s * offset[..., 0] + c * offset[..., 1]
    return np.stack([x, y, wrap_angle(pose[..., 2] + offset[..., 2])], axis=-1)


@dataclass(frozen=True, eq=False)
class DriveResult:
    """Outcome of one straight drive."""

    pose: FloatArray  # (3,) reached pose in map
    distance: float  # m actually travelled (≥ 0, backwards too)
    collided: bool
    contact_map: FloatArray | None  # (2,) contact point in map, on a segment
    contact_base: FloatArray | None  # (2,) the same in base_link, |p| == radius
    duration: float | None = None  # s from the start to the stop (the contact), if speed given


def contact_in_base(contact_map: FloatArray, pose: FloatArray, radius: float) -> FloatArray:
    """The touch sensor's reading: the contact point in ``base_link``, exactly on the perimeter."""
    p = to_base(contact_map, pose)
    norm = math.hypot(p[0], p[1])
    return p * (radius / norm) if norm > 0 else np.array([radius, 0.0])


def drive(
    world: World, pose: FloatArray, distance: float, *, radius: float, speed: float | None = None
) -> DriveResult:
    """Drive the disc straight from ``pose`` by ``distance`` m (negative: backwards).

    Stops at the first contact with a segment (exact swept-disc test). With ``speed`` (m/s) the
    result also says how long the drive took, i.e. the time of the contact after the start.
    """
    pose = np.asarray(pose, dtype=np.float64)
    sign = 1.0 if distance >= 0 else -1.0
    u = sign * np.array([[math.cos(pose[2]), math.sin(pose[2])]])
    s, contact = geometry.swept_disc_contact(
        pose[None, :2], u, np.array([abs(distance)]), radius, world.segments
    )
    hit = bool(np.isfinite(s[0]))
    travelled = float(s[0]) if hit else abs(distance)
    reached = np.array([*(pose[:2] + travelled * u[0]), pose[2]])
    duration = None if speed is None else travelled / speed
    if not hit:
        return DriveResult(reached, travelled, False, None, None, duration)
    base = contact_in_base(contact[0], reached, radius)
    return DriveResult(reached, travelled, True, contact[0], base, duration)


def odometry_increments(
    ds: FloatArray, dyaw: FloatArray, cfg: OdometryConfig, *, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """What the wheels report for true increments: systematic errors plus random walk.

    ``Δs_odom = Δs (1 + e_s) + σ_s √|Δs| z1`` and
    ``Δψ_odom = Δψ (1 + e_ψ) + κ Δs + √(σ_ψ² |Δψ| + σ_d² |Δs|) z2``, with ``z`` standard normal,
    so the error variance grows linearly with distance and angle whatever the sampling rate.

    Args:
        ds: (n,) signed distance driven along the heading in each interval, m.
        dyaw: (n,) rotation in each interval, rad.
        cfg: the odometry error model.
        rng: draws an (n, 2) array of standard normals (always, so streams stay aligned).

    Returns:
        ``(ds_odom, dyaw_odom)``, each (n,).
    """
    z = rng.standard_normal((ds.shape[0], 2))
    ads, ady = np.abs(ds), np.abs(dyaw)
    ds_odom = ds * (1.0 + cfg.distance_scale_error) + cfg.distance_noise * np.sqrt(ads) * z[:, 0]
    spread = np.sqrt(cfg.rotation_noise**2 * ady + cfg.drive_yaw_noise**2 * ads)
    dyaw_odom = (
        dyaw * (1.0 + cfg.rotation_scale_error) + cfg.curvature_error * ds + spread * z[:, 1]
    )
    return ds_odom, dyaw_odom


def dead_reckon(ds: FloatArray, dyaw: FloatArray, start: FloatArray) -> FloatArray:
    """Integrate increments from ``start`` (3,): (n, 3) pose after each, yaw wrapped to [-π, π).

    Each interval moves along the mean heading of the interval (exact for pure turns and pure
    straight drives, second order for arcs).
    """
    yaw = start[2] + np.cumsum(dyaw)
    mid = yaw - 0.5 * dyaw
    x = start[0] + np.cumsum(ds * np.cos(mid))
    y = start[1] + np.cumsum(ds * np.sin(mid))
    return np.stack([x, y, wrap_angle(yaw)], axis=1)
