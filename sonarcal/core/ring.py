"""Sonar rings: where each transducer sits on the robot, its cone and its limits (``--ring``).

A :class:`Ring` is pure data: ``poses`` (t, 3) of transducers ``0 … t-1`` in the body frame
(x, y metres, heading radians), one cone width and range limits for all of them. Built in:
``pioneer3dx`` (ARIA's ``p3dx.p`` table, 16 transducers, 30°, 0.1–5 m, 5 m meaning no echo) and
``pioneer3dx-front`` (its transducers 0–7, ids kept). Any other ring is a TOML file
(docs/logs.md#sonar-rings)::

    field_of_view_deg = 30.0     # cone width, degrees
    min_range = 0.1              # metres
    max_range = 5.0              # metres
    no_echo_range = 5.0          # optional (default max_range): a reading at or beyond it is +inf
    transducers = [              # in ring order: transducer i is row i
      [0.069, 0.136, 90.0],      # x m, y m, heading degrees (body frame)
      ...
    ]

    [bumpers]                    # optional: bumper segments, by the contact message's bool array
    front_bumpers = [60.0, 30.0, 0.0, -30.0, -60.0]   # bearing of segment i, degrees
    rear_bumpers = [120.0, 150.0, 180.0, -150.0, -120.0]

The built-in rings place no bumper: ARIA's tables give the segments' count, not their bearings, so
a RosAria bump without a ring file's ``[bumpers]`` is placed in the direction of motion.

Transducer ``i``'s frame is ``sonar_<i>`` (:func:`transducer_frame`), the name a simulated ring
publishes and the frame a ring topic's readings are given.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError, unreadable

FloatArray = NDArray[np.float64]
ECHO_TOLERANCE = 1e-3  # metres: ARIA reports whole millimetres; float32 points round below that

# ARIA's p3dx.p: SonarUnit i x_mm y_mm heading_deg
PIONEER3DX_MM_DEG = (
    (69, 136, 90),
    (114, 119, 50),
    (148, 78, 30),
    (166, 27, 10),
    (166, -27, -10),
    (148, -78, -30),
    (114, -119, -50),
    (69, -136, -90),
    (-157, -136, -90),
    (-203, -119, -130),
    (-237, -78, -150),
    (-255, -27, -170),
    (-255, 27, 170),
    (-237, 78, 150),
    (-203, 119, 130),
    (-157, 136, 90),
)
BUMPER_FIELDS = ("front_bumpers", "rear_bumpers")  # RosAria's BumperState bool arrays
_KEYS = {"field_of_view_deg", "min_range", "max_range", "no_echo_range", "transducers", "bumpers"}


@dataclass(frozen=True, eq=False)
class Ring:
    """A sonar ring (see the module docstring).

    ``poses`` (t, 3) x, y (m), heading (rad) in the body frame; ``ids`` (t,) each transducer's
    number; ``field_of_view`` rad; ``min_range``, ``max_range`` and ``no_echo_range`` m;
    ``bumpers``: per bool-array field of the contact message, each segment's bearing (rad).
    """

    name: str
    poses: FloatArray
    ids: NDArray[np.int64]
    field_of_view: float
    min_range: float
    max_range: float
    no_echo_range: float
    bumpers: Mapping[str, FloatArray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    def pose_of(self, transducer: int) -> FloatArray | None:
        """The pose (3,) of transducer number ``transducer``; None when the ring has none."""
        where = np.flatnonzero(self.ids == transducer)
        return self.poses[int(where[0])] if where.size else None

    def echo_points(self, ranges: FloatArray) -> FloatArray:
        """(t, 2) body-frame points of echoes at ``ranges`` (t,) m along each transducer's axis."""
        x, y, heading = self.poses.T
        return np.column_stack([x + ranges * np.cos(heading), y + ranges * np.sin(heading)])

    def ranges_from_points(self, points: FloatArray) -> FloatArray:
        """(k, u) distances (m) of body-frame echo points (k, u, 2) of transducers ``0 … u-1``
        (u ≤ t) from each one; ``+inf`` at or beyond ``no_echo_range`` less
        :data:`ECHO_TOLERANCE`."""
        positions = self.poses[: points.shape[-2], :2]
        distance = np.hypot(*np.moveaxis(points - positions, -1, 0))
        return np.where(distance >= self.no_echo_range - ECHO_TOLERANCE, np.inf, distance)


def transducer_frame(transducer: int) -> str:
    """The frame of transducer ``transducer`` of a ring: ``sonar_<i>``."""
    return f"sonar_{transducer}"


def transducer_of(frame: str) -> int | None:
    """The transducer number a frame such as ``sonar_3`` (or ``/robot/sonar3``) names, if any."""
    match = re.search(r"(\d+)$", frame)
    return int(match.group(1)) if match else None


def pioneer3dx() -> Ring:
    """ARIA's Pioneer 3-DX ring: 16 transducers, 30° cones, 0.1–5 m, 5 m = no echo."""
    table = np.asarray(PIONEER3DX_MM_DEG, dtype=np.float64)
    poses = np.column_stack([table[:, :2] / 1000.0, np.radians(table[:, 2])])
    return Ring("pioneer3dx", poses, np.arange(16), math.radians(30.0), 0.1, 5.0, 5.0)


def _front(ring: Ring) -> Ring:
    return Ring(
        "pioneer3dx-front",
        ring.poses[:8],
        ring.ids[:8],
        ring.field_of_view,
        ring.min_range,
        ring.max_range,
        ring.no_echo_range,
    )


def pioneer3dx_front() -> Ring:
    """The front half of :func:`pioneer3dx`: transducers 0–7."""
    return _front(pioneer3dx())


BUILT_IN = {"pioneer3dx": pioneer3dx, "pioneer3dx-front": pioneer3dx_front}


def _number(data: Mapping[str, Any], key: str, where: str) -> float:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where}: {key} must be a finite number, got {value!r}")
    return float(value)


def _poses(value: Any, where: str) -> FloatArray:
    """(t, 3) poses from rows ``[x_m, y_m, heading_deg]``."""
    rows = value if isinstance(value, list) else None
    if not rows or not all(
        isinstance(r, list)
        and len(r) == 3
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in r)
        for r in rows
    ):
        raise ConfigError(
            f"{where}: transducers must be a non-empty list of [x_m, y_m, heading_deg] rows, "
            f"got {value!r}"
        )
    table = np.asarray(rows, dtype=np.float64)
    if not np.isfinite(table).all():
        raise ConfigError(f"{where}: transducers must hold finite numbers")
    return np.column_stack([table[:, :2], np.radians(table[:, 2])])


def ring_from_dict(data: Mapping[str, Any], name: str) -> Ring:
    """A ring from the keys of a ring file (``name`` says where it came from in messages).

    Raises:
        ConfigError: an unknown or missing key, a wrong type, or limits out of order.
    """
    unknown = set(data) - _KEYS
    if unknown:
        raise ConfigError(
            f"{name}: unknown key {sorted(unknown)[0]}; valid keys: {', '.join(sorted(_KEYS))}"
        )
    missing = sorted(_KEYS - {"no_echo_range", "bumpers"} - set(data))
    if missing:
        raise ConfigError(f"{name}: missing key {missing[0]}")
    fov = _number(data, "field_of_view_deg", name)
    lo, hi = _number(data, "min_range", name), _number(data, "max_range", name)
    no_echo = _number(data, "no_echo_range", name) if "no_echo_range" in data else hi
    if not 0 < fov < 360:
        raise ConfigError(f"{name}: field_of_view_deg must be in (0, 360), got {fov:g}")
    if not 0 <= lo < hi <= no_echo:
        raise ConfigError(
            f"{name}: need 0 <= min_range < max_range <= no_echo_range, got {lo:g}, {hi:g}, "
            f"{no_echo:g}"
        )
    poses = _poses(data["transducers"], name)
    bumpers = _bumpers(data.get("bumpers", {}), name)
    return Ring(name, poses, np.arange(len(poses)), math.radians(fov), lo, hi, no_echo, bumpers)


def _bumpers(value: Any, where: str) -> dict[str, FloatArray]:
    """Per message field, the segments' bearings (rad) from ``[bumpers]`` rows of degrees."""
    unknown = sorted(set(value) - set(BUMPER_FIELDS)) if isinstance(value, Mapping) else []
    if unknown:
        raise ConfigError(
            f"{where}: unknown [bumpers] field {unknown[0]}; valid: {', '.join(BUMPER_FIELDS)}"
        )
    if not isinstance(value, Mapping) or not all(
        isinstance(row, list)
        and row
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
        and all(math.isfinite(v) for v in row)
        for row in value.values()
    ):
        raise ConfigError(
            f"{where}: [bumpers] must map each bool-array field of the contact message to a "
            f"non-empty list of segment bearings in degrees, got {value!r}"
        )
    return {str(name): np.radians(np.asarray(row, dtype=np.float64)) for name, row in value.items()}


def load_ring(spec: str) -> Ring:
    """The built-in ring named ``spec``, or the ring of the TOML file at path ``spec``.

    Raises:
        ConfigError: neither a built-in name nor a readable, valid ring file.
    """
    if spec in BUILT_IN:
        return BUILT_IN[spec]()
    path = Path(spec)
    if path.suffix != ".toml":
        raise ConfigError(
            f"--ring {spec!r}: not a built-in ring ({', '.join(BUILT_IN)}) nor a .toml file"
        )
    try:
        data = tomllib.loads(path.read_text())
    except OSError as err:
        raise ConfigError(f"--ring {unreadable(spec, err)}") from err
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"--ring {spec}: not valid TOML ({err})") from err
    return ring_from_dict(data, path.name)
