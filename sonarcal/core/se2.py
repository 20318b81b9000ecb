"""Planar rigid transforms (SE(2)) as ``(..., 3)`` arrays ``[x, y, yaw]`` (metres, radians).

``compose(a, b)`` is the pose of frame b given in frame a's parent: ``T_parent_b = T_parent_a ·
T_a_b``. All functions broadcast over leading dimensions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Angles wrapped to [-π, π)."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


def compose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """``a ∘ b``: (..., 3) poses."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def invert(a: ArrayLike) -> FloatArray:
    """``a⁻¹``: (..., 3) poses."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def transform_points(pose: ArrayLike, points: ArrayLike) -> FloatArray:
    """Points (..., 2) given in frame ``pose`` (3,) expressed in the pose's parent frame."""
    pose = np.asarray(pose, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    x = pose[..., 0] + c * points[..., 0] - s * points[..., 1]
    y = pose[..., 1] + s * points[..., 0] + c * points[..., 1]
    return np.stack([x, y], axis=-1)


def interpolate(times: ArrayLike, poses: ArrayLike, at: ArrayLike) -> FloatArray:
    """Poses at times ``at``: position linear, heading along the shorter arc.

    Args:
        times: (m,) strictly increasing seconds.
        poses: (m, 3) poses at ``times``.
        at: (k,) query times within ``[times[0], times[-1]]`` (clamped outside).

    Returns:
        (k, 3) interpolated poses.
    """
    times = np.asarray(times, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    at = np.clip(np.asarray(at, dtype=np.float64), times[0], times[-1])
    if times.shape[0] == 1:
        return np.repeat(poses[:1], at.shape[0], axis=0)
    hi = np.clip(np.searchsorted(times, at, side="right"), 1, times.shape[0] - 1)
    lo = hi - 1
    span = times[hi] - times[lo]
    frac = np.where(span > 0, (at - times[lo]) / np.where(span > 0, span, 1.0), 0.0)
    xy = poses[lo, :2] + frac[:, None] * (poses[hi, :2] - poses[lo, :2])
    dyaw = wrap_angle(poses[hi, 2] - poses[lo, 2])
    yaw = wrap_angle(poses[lo, 2] + frac * dyaw)
    return np.column_stack([xy, yaw])


def yaw_from_quaternion(qx: ArrayLike, qy: ArrayLike, qz: ArrayLike, qw: ArrayLike) -> FloatArray:
    """Yaw (rotation about +z) of quaternions, radians; roll and pitch are ignored."""
    qx, qy, qz, qw = (np.asarray(q, dtype=np.float64) for q in (qx, qy, qz, qw))
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
