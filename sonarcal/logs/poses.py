"""A stream of timed planar poses (odometry, ground truth), interpolated at query times.

Pure numpy. Poses arrive in non-decreasing time; :meth:`PoseTrack.at` interpolates with
:func:`sonarcal.core.se2.interpolate` (position linearly, heading on the shorter arc) and refuses a
time whose latest pose at or before it is more than ``max_gap_s`` older (the rule extract uses).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..core import se2

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class PoseTrack:
    """Timed poses (ns, (x, y, yaw)); memory holds what :meth:`trim` has not dropped."""

    def __init__(self, max_gap_s: float = 1.0) -> None:
        self.max_gap_ns = round(max_gap_s * 1e9)
        self.time_ns: IntArray = np.zeros(0, np.int64)
        self.pose: FloatArray = np.zeros((0, 3))

    def append(self, time_ns: IntArray, pose: FloatArray) -> None:
        """Add poses (k,) ns, (k, 3); non-finite poses are skipped."""
        finite = np.isfinite(pose).all(axis=1)
        self.time_ns = np.concatenate([self.time_ns, time_ns[finite]])
        self.pose = np.concatenate([self.pose, pose[finite]])

    @property
    def horizon(self) -> int | None:
        """The newest time held, ns (None when empty)."""
        return int(self.time_ns[-1]) if self.time_ns.size else None

    def at(self, time_ns: IntArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Poses (k, 3) at times (k,) ns, and which of them are backed by a recent pose (k,).

        A time beyond the newest pose gets that pose (the caller waits for newer poses unless
        the stream has ended).
        """
        k = time_ns.shape[0]
        if self.time_ns.size == 0:
            return np.zeros((k, 3)), np.zeros(k, dtype=bool)
        before = np.searchsorted(self.time_ns, time_ns, side="right") - 1
        ok = before >= 0
        ok &= time_ns - self.time_ns[np.maximum(before, 0)] <= self.max_gap_ns
        origin = self.time_ns[0]  # seconds relative to the first pose keep float64 exact
        poses = se2.interpolate(
            (self.time_ns - origin) / 1e9, self.pose, (time_ns - origin).astype(np.float64) / 1e9
        )
        return poses, ok

    def trim(self, before_ns: int) -> None:
        """Forget poses older than ``before_ns`` except the last one before it."""
        keep = max(int(np.searchsorted(self.time_ns, before_ns, side="right")) - 1, 0)
        self.time_ns = self.time_ns[keep:]
        self.pose = self.pose[keep:]
