"""The streams every stage passes on: range readings, odometry poses and contacts, as arrays.

Plain frozen records, filled by the log readers (:mod:`sonarcal.logs`) and consumed by the
segmenter (:mod:`sonarcal.labels.segmentation`) and the map builder (:mod:`sonarcal.maps.convert`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Readings:
    """Range readings: ``time_ns`` (r,) int64, ``range_m`` (r,) float64, ``sensor`` (r,) int64
    index into the builder's sensor mounts."""

    time_ns: IntArray
    range_m: FloatArray
    sensor: IntArray


@dataclass(frozen=True)
class Odometry:
    """Robot body poses in the odometry frame: ``time_ns`` (m,) int64, ``pose`` (m, 3) x, y, yaw."""

    time_ns: IntArray
    pose: FloatArray


@dataclass(frozen=True)
class Contacts:
    """Collision events: ``time_ns`` (c,) int64; ``point_body`` (c, 2) the contact point in the
    body frame, NaN when the message gives none; ``bearing`` (c,) radians in the body frame where
    only a direction is known, NaN when it gives none either (then the direction of motion is
    used)."""

    time_ns: IntArray
    point_body: FloatArray
    bearing: FloatArray
