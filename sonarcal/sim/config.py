"""The simulator's one typed configuration: frozen dataclasses, validated when built.

``SimConfig`` has six sections, ``world``, ``robot``, ``sonar``, ``odometry``, ``drive`` and
``mapping``; a TOML
file (``--config``) overrides any of their keys. Every value is checked once, when its section is
constructed (also by :func:`dataclasses.replace`): a wrong type or an out-of-range value raises
:class:`~sonarcal.errors.ConfigError` naming the dotted key (``sonar.max_range``). Units are SI:
metres, seconds, radians; each field's documentation (:func:`describe_fields`) says which.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from ..errors import ConfigError

AfterCollision = Literal["relocate", "reverse"]


def _p(
    default: Any,
    doc: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> Any:
    """A config field with its documentation and bounds (``lo``/``hi``, open if ``*_open``)."""
    meta = {"doc": doc, "lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open}
    return field(default=default, metadata=meta)


def _coerce(key: str, value: Any, kind: Any) -> Any:
    """``value`` as the annotated ``kind``; a wrong type is a ConfigError naming ``key``."""
    origin = typing.get_origin(kind)
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key} must be true or false, got {value!r}")
    if kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"{key} must be an integer, got {value!r}")
    if kind is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            out = float(value)
            if not math.isfinite(out):
                raise ConfigError(f"{key} must be a finite number, got {value!r}")
            return out
        raise ConfigError(f"{key} must be a number, got {value!r}")
    if kind is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{key} must be a string, got {value!r}")
    if origin is Literal:
        choices = typing.get_args(kind)
        if value in choices and isinstance(value, str):
            return value
        raise ConfigError(f"{key} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    if origin is tuple:
        items = typing.get_args(kind)
        if not isinstance(value, list | tuple) or len(value) != len(items):
            raise ConfigError(f"{key} must be a list of {len(items)} numbers, got {value!r}")
        return tuple(
            _coerce(f"{key}[{i}]", v, t) for i, (v, t) in enumerate(zip(value, items, strict=True))
        )
    raise TypeError(f"unsupported config type {kind!r} for {key}")  # a programming error


def _check_bounds(key: str, value: Any, meta: Mapping[str, Any]) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    if isinstance(value, tuple) or (lo is None and hi is None):
        return
    below = lo is not None and (value <= lo if meta["lo_open"] else value < lo)
    above = hi is not None and (value >= hi if meta["hi_open"] else value > hi)
    if below or above:
        if hi is None:
            rule = f"{'>' if meta['lo_open'] else '>='} {lo:g}"
        elif lo is None:
            rule = f"{'<' if meta['hi_open'] else '<='} {hi:g}"
        else:
            left = "(" if meta["lo_open"] else "["
            right = ")" if meta["hi_open"] else "]"
            rule = f"in {left}{lo:g}, {hi:g}{right}"
        raise ConfigError(f"{key} must be {rule}, got {value!r}")


@dataclass(frozen=True)
class _Section:
    """Base of every section: coerces and validates its fields on construction."""

    SECTION: ClassVar[str] = ""

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            key = f"{self.SECTION}.{f.name}"
            value = _coerce(key, getattr(self, f.name), hints[f.name])
            _check_bounds(key, value, f.metadata)
            object.__setattr__(self, f.name, value)
        self._check()

    def _check(self) -> None:
        """Checks that involve several fields (overridden by sections that need them)."""

    def _order(self, low: str, high: str) -> None:
        if getattr(self, low) > getattr(self, high):
            raise ConfigError(
                f"{self.SECTION}.{low} ({getattr(self, low)!r}) must not exceed "
                f"{self.SECTION}.{high} ({getattr(self, high)!r})"
            )


@dataclass(frozen=True)
class WorldConfig(_Section):
    """Random worlds: a rectangular room with polygonal obstacles, or a world file."""

    SECTION: ClassVar[str] = "world"
    world_every: int = _p(100, "episodes per random world (a new world after that many)", lo=1)
    file: str = _p(
        "", "world file (TOML, see docs/simulator.md) used for every episode; '' = random"
    )
    room_size_min: float = _p(4.0, "smallest side of the random rectangular room, m", lo=1.5)
    room_size_max: float = _p(10.0, "largest side of the random room, m", lo=1.5, hi=100.0)
    obstacles_min: int = _p(2, "fewest random obstacles per world", lo=0)
    obstacles_max: int = _p(8, "most random obstacles per world", lo=0, hi=200)
    obstacle_size_min: float = _p(0.3, "smallest side of a box / polygon diameter, m", lo=0.01)
    obstacle_size_max: float = _p(1.5, "largest side of a box / polygon diameter, m", lo=0.01)
    wall_length_min: float = _p(0.8, "shortest free-standing oblique wall, m", lo=0.01)
    wall_length_max: float = _p(3.0, "longest free-standing oblique wall, m", lo=0.01)
    reflection_min: float = _p(0.2, "lowest random reflection coefficient", lo=0.0, hi=1.0)
    reflection_max: float = _p(1.0, "highest random reflection coefficient", lo=0.0, hi=1.0)
    specular_probability: float = _p(
        0.5, "chance that a random surface is smooth (specular) rather than rough", lo=0.0, hi=1.0
    )
    map_resolution: float = _p(0.05, "cell size of the rasterised ground-truth map, m", lo=0.001)

    def _check(self) -> None:
        self._order("room_size_min", "room_size_max")
        self._order("obstacles_min", "obstacles_max")
        self._order("obstacle_size_min", "obstacle_size_max")
        self._order("wall_length_min", "wall_length_max")
        self._order("reflection_min", "reflection_max")
        longest = max(self.obstacle_size_max * math.sqrt(2.0), self.wall_length_max)
        if longest >= self.room_size_min:
            raise ConfigError(
                f"world.room_size_min ({self.room_size_min}) must exceed the largest obstacle "
                f"({longest:.3g} m: obstacle_size_max·√2 or wall_length_max)"
            )


@dataclass(frozen=True)
class RobotConfig(_Section):
    """A disc robot with a differential drive and touch sensors all round its perimeter."""

    SECTION: ClassVar[str] = "robot"
    radius: float = _p(
        0.25, "radius of the robot's disc, m (touch sensors on its perimeter)", lo=0.01
    )
    speed: float = _p(0.5, "straight driving speed, m/s", lo=0.0, lo_open=True, hi=10.0)
    turn_rate: float = _p(
        2.0, "rotation rate when turning in place, rad/s", lo=0.0, lo_open=True, hi=20.0
    )


@dataclass(frozen=True)
class SonarConfig(_Section):
    """A Polaroid 6500-class ultrasonic ranger: piston transducer, first-echo detection."""

    SECTION: ClassVar[str] = "sonar"
    beam_width: float = _p(
        math.radians(30.0),
        "full width of the main lobe between its first nulls, rad (sets ka of the piston)",
        lo=math.radians(1.0),
        hi=math.radians(170.0),
    )
    side_lobes: int = _p(1, "side lobes covered by the rays (0 = main lobe only)", lo=0, hi=3)
    rays: int = _p(
        61, "rays sampling the beam, spread evenly over the covered width", lo=3, hi=4001
    )
    field_of_view: float = _p(
        math.radians(30.0), "field_of_view reported in sensor_msgs/Range, rad", lo=0.0, hi=math.pi
    )
    min_range: float = _p(0.15, "closest range the sensor reports, m (closer: -inf)", lo=0.0)
    max_range: float = _p(5.0, "farthest range the sensor reports, m (farther: +inf)", lo=0.01)
    threshold_db: float = _p(
        -40.0,
        "detection threshold, dB re the echo of a perfect reflector at 1 m on axis",
        lo=-200.0,
        hi=40.0,
    )
    spreading_exponent: float = _p(1.0, "echo amplitude falls as range**-exponent", lo=0.0, hi=4.0)
    absorption_db_per_m: float = _p(
        1.6, "air absorption per metre of the two-way path, dB/m", lo=0.0, hi=20.0
    )
    critical_angle: float = _p(
        math.radians(8.0),
        "incidence angle beyond which a specular surface returns nothing, rad",
        lo=0.0,
        hi=math.pi / 2,
        lo_open=True,
    )
    diffuse_exponent: float = _p(
        1.0, "rough surfaces return amplitude cos(incidence)**exponent", lo=0.0, hi=10.0
    )
    corner_reflections: bool = _p(
        True, "trace a second specular bounce (corners, retro-reflection, multipath)"
    )
    noise_std: float = _p(0.005, "range noise standard deviation at zero range, m", lo=0.0)
    noise_std_per_m: float = _p(0.01, "growth of the range noise std per metre of range", lo=0.0)
    quantisation: float = _p(0.01, "step the reported range is rounded to, m (0 = none)", lo=0.0)
    air_temperature_c: float = _p(20.0, "temperature of the air, °C", lo=-60.0, hi=80.0)
    calibration_temperature_c: float = _p(
        20.0, "temperature the sensor's speed of sound assumes, °C", lo=-60.0, hi=80.0
    )
    mount: tuple[float, float, float] = _p(
        (0.0, 0.0, 0.0), "sonar pose in base_link: x, y (m), yaw (rad)"
    )

    def _check(self) -> None:
        if self.min_range >= self.max_range:
            raise ConfigError(
                f"sonar.min_range ({self.min_range}) must be below sonar.max_range "
                f"({self.max_range})"
            )
        if not all(math.isfinite(v) for v in self.mount):
            raise ConfigError(f"sonar.mount must hold finite numbers, got {self.mount!r}")


@dataclass(frozen=True)
class OdometryConfig(_Section):
    """Dead reckoning from the wheels: systematic scale errors plus random-walk noise."""

    SECTION: ClassVar[str] = "odometry"
    distance_scale_error: float = _p(
        0.01, "relative error of measured distance (wheel radius error)", lo=-0.5, hi=0.5
    )
    rotation_scale_error: float = _p(
        0.02, "relative error of measured rotation (wheel-base error)", lo=-0.5, hi=0.5
    )
    curvature_error: float = _p(
        0.005, "heading error per metre of straight driving (unequal wheels), rad/m", lo=-1, hi=1
    )
    distance_noise: float = _p(0.01, "random distance error std after 1 m, m/√m", lo=0.0)
    rotation_noise: float = _p(
        0.01, "random heading error std after 1 rad turned, rad/√rad", lo=0.0
    )
    drive_yaw_noise: float = _p(0.005, "random heading error std after 1 m driven, rad/√m", lo=0.0)


@dataclass(frozen=True)
class DriveConfig(_Section):
    """Sense-and-drive: a reading, then up to ``segments`` turns and straight drives."""

    SECTION: ClassVar[str] = "drive"
    segments: int = _p(
        5, "straight segments per episode at most (a collision ends it)", lo=1, hi=1000
    )
    segment_length_min: float = _p(0.2, "shortest straight segment, m", lo=0.0)
    segment_length_max: float = _p(1.5, "longest straight segment, m", lo=0.0, lo_open=True)
    odom_rate_hz: float = _p(10.0, "odometry sampling rate while moving, Hz", lo=0.01, hi=1000.0)
    pause: float = _p(0.1, "rest before each reading (also before the first), s", lo=0.001)
    after_collision: AfterCollision = _p(  # noqa: RUF009 (a str default)
        "relocate",
        "'relocate': carried to a random free pose (odometry blind); 'reverse': back off",
    )
    reverse_distance: float = _p(
        0.3, "back-off distance after a collision in 'reverse' mode, m", lo=0
    )
    clearance: float = _p(0.05, "free margin around the disc at a random start pose, m", lo=0.0)
    straight_first: float = _p(
        0.0,
        "chance that an episode's first segment drives straight ahead (along a forward sonar's "
        "boresight: more labels in the beam); 0 = the paper's random direction",
        lo=0.0,
        hi=1.0,
    )

    def _check(self) -> None:
        self._order("segment_length_min", "segment_length_max")


MappingStyle = Literal["wander", "wall-follow"]


@dataclass(frozen=True)
class MappingConfig(_Section):
    """A continuous mapping drive (``duration > 0``) instead of sense-and-drive episodes."""

    SECTION: ClassVar[str] = "mapping"
    duration: float = _p(
        0.0, "length of a continuous mapping drive, s; 0 = sense-and-drive episodes", lo=0.0
    )
    style: MappingStyle = _p(  # noqa: RUF009 (a str default)
        "wander", "'wander': random curves; 'wall-follow': keep a wall on the right"
    )
    speed: float = _p(0.4, "forward speed while cruising, m/s", lo=0.0, lo_open=True, hi=2.0)
    sonar_rate_hz: float = _p(10.0, "sonar (and odometry) rate of a mapping drive, Hz", lo=0.1)
    lookahead: float = _p(
        0.35, "free travel ahead the robot keeps; with less it turns away, m", lo=0.0
    )
    turn_rate: float = _p(1.0, "rotation rate when turning away, rad/s", lo=0.0, lo_open=True)
    wander: float = _p(0.6, "spread of the random turn rate while cruising, rad/s", lo=0.0)
    wall_distance: float = _p(
        0.5, "'wall-follow': free distance kept to the wall on the right, m", lo=0.0
    )


@dataclass(frozen=True)
class SimConfig:
    """Everything the simulator does, in one frozen value (recorded in the log's metadata)."""

    world: WorldConfig = field(default_factory=WorldConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    sonar: SonarConfig = field(default_factory=SonarConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)


SECTIONS: dict[str, type[_Section]] = {
    "world": WorldConfig,
    "robot": RobotConfig,
    "sonar": SonarConfig,
    "odometry": OdometryConfig,
    "drive": DriveConfig,
    "mapping": MappingConfig,
}


def default_config() -> SimConfig:
    """The defaults of every section."""
    return SimConfig()


def config_to_dict(cfg: SimConfig) -> dict[str, dict[str, Any]]:
    """The full configuration as plain JSON-able data (tuples become lists)."""
    out: dict[str, dict[str, Any]] = {}
    for name in SECTIONS:
        section = getattr(cfg, name)
        out[name] = {
            f.name: list(v) if isinstance(v := getattr(section, f.name), tuple) else v
            for f in dataclasses.fields(section)
        }
    return out


def _valid(names: typing.Iterable[str]) -> str:
    return ", ".join(sorted(names))


def config_from_dict(data: Mapping[str, Any], base: SimConfig | None = None) -> SimConfig:
    """``base`` (default: the defaults) with the sections and keys of ``data`` replaced.

    Raises:
        ConfigError: an unknown section or key (listing the valid ones), a wrong type or an
            out-of-range value (naming the dotted key).
    """
    cfg = default_config() if base is None else base
    if not isinstance(data, Mapping):
        raise ConfigError(f"configuration must be a table of sections, got {data!r}")
    replaced: dict[str, Any] = {}
    for name, values in data.items():
        if name not in SECTIONS:
            raise ConfigError(f"unknown section [{name}]; valid sections: {_valid(SECTIONS)}")
        if not isinstance(values, Mapping):
            raise ConfigError(f"[{name}] must be a table of keys, got {values!r}")
        section = getattr(cfg, name)
        known = {f.name for f in dataclasses.fields(section)}
        for key in values:
            if key not in known:
                raise ConfigError(f"unknown key {name}.{key}; valid keys: {_valid(known)}")
        replaced[name] = dataclasses.replace(section, **values)
    return dataclasses.replace(cfg, **replaced)


EXACT_ODOMETRY = {  # overrides for odometry without systematic or random error
    f"odometry.{name}": 0.0
    for name in (
        "distance_scale_error",
        "rotation_scale_error",
        "curvature_error",
        "distance_noise",
        "rotation_noise",
        "drive_yaw_noise",
    )
}


def with_overrides(cfg: SimConfig, /, **dotted: Any) -> SimConfig:
    """``cfg`` with dotted keys replaced, e.g. ``with_overrides(cfg, **{"drive.segments": 3})``.

    ``drive__segments=3`` is accepted too, so plain keyword arguments work. Values are validated
    as if read from TOML.
    """
    nested: dict[str, dict[str, Any]] = {}
    for key, value in dotted.items():
        section, sep, name = key.replace("__", ".").partition(".")
        if not sep or not name:
            raise ConfigError(f"override {key!r} must be 'section.key'")
        nested.setdefault(section, {})[name] = value
    return config_from_dict(nested, base=cfg)


def describe_fields() -> list[tuple[str, str, Any]]:
    """``(dotted key, documentation, default)`` for every key, in declaration order (for docs)."""
    rows: list[tuple[str, str, Any]] = []
    for name, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            rows.append((f"{name}.{f.name}", str(f.metadata.get("doc", "")), f.default))
    return rows
