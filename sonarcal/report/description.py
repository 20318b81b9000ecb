"""What ``sonarcal info`` says about a file: one frozen description per kind, which the CLI renders
and ``info --json`` prints as :meth:`to_json` (``docs/formats.md`` lists the keys).

:class:`LogDescription` (a log or a grids file), :class:`SamplesDescription`,
:class:`ModelDescription`, :class:`StatsDescription` and :class:`MapsDescription`;
:mod:`sonarcal.report.info` reads files into them. What an ``.npz`` file's ``meta`` stores as it
likes (sources, options, hyper-parameters, scores, …) is kept as that JSON. Lengths in metres,
angles in radians, rates in Hz, durations in seconds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Literal

from ..core.grid import Grid
from ..core.samples import SensorLimits
from ..logs.totals import DamageSummary


def _json_dict(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``asdict``'s dict factory: tuples become JSON lists."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in pairs}


def _as_json(description: Any) -> dict[str, Any]:
    return asdict(description, dict_factory=_json_dict)


def _with_grid_json(description: Any) -> dict[str, Any]:
    """``kind`` and the fields of an ``.npz`` file's description, its grid and sensor as stored."""
    out = {"kind": description.kind, **_as_json(description)}
    out["grid"], out["sensor"] = description.grid.to_json(), description.sensor.to_json()
    return out


# ----------------------------------------------------------------------------- logs


@dataclass(frozen=True)
class TopicEntry:
    """A log's topic: message ``type``, ``count`` (None: unknown) and mean rate (None: no messages
    or duration)."""

    topic: str
    type: str
    count: int | None
    rate_hz: float | None


@dataclass(frozen=True)
class SensorEntry:
    """The Range readings of one topic and ``frame_id``: the first reading's limits (m) and field
    of view (rad), the count of each kind of reading, and the finite ranges seen (min, max m;
    None without one)."""

    topic: str
    frame_id: str
    readings: int
    min_range: float
    max_range: float
    field_of_view: float
    valid: int
    no_echo: int
    too_close: int
    nan: int
    outside_limits: int
    range_seen: tuple[float, float] | None


@dataclass(frozen=True)
class TransducerPose:
    """Where a transducer sits in the body frame: x, y (m) and heading (rad)."""

    x: float
    y: float
    heading: float


@dataclass(frozen=True)
class TransducerEntry:
    """One transducer frame of a range-source topic: its pose (None: nothing places it) and what
    placed it (``tf``, ``ring NAME``), readings, rate (Hz over its first to last reading; None
    with one reading), no-echo share (None without readings) and empty ring slots."""

    topic: str
    frame_id: str
    pose: TransducerPose | None
    pose_from: str | None
    readings: int
    rate_hz: float | None
    no_echo_share: float | None
    empty_readings: int


@dataclass(frozen=True)
class OdometryEntry:
    """An Odometry topic: the frames of its first message and its message count (None: unknown)."""

    topic: str
    frame_id: str
    child_frame_id: str
    count: int | None


@dataclass(frozen=True)
class ContactEntry:
    """A topic of a bumper type ``extract`` reads: its message type and count (None: unknown)."""

    topic: str
    type: str
    count: int | None


@dataclass(frozen=True)
class TransformEntry:
    """A transform: ``child`` in ``parent`` at x, y, z (m) and yaw (rad)."""

    parent: str
    child: str
    x: float
    y: float
    z: float
    yaw: float


@dataclass(frozen=True)
class MapSize:
    """An occupancy grid's size in cells."""

    width: int
    height: int


@dataclass(frozen=True)
class MapStats:
    """The last map of an OccupancyGrid topic: size (cells, and m), cell size (m), origin
    (x, y m, yaw rad), and the fractions of its cells known, occupied and free."""

    topic: str
    frame: str
    width: int
    height: int
    resolution: float
    size_m: tuple[float, ...]
    origin: tuple[float, ...]
    known_fraction: float
    occupied_fraction: float
    free_fraction: float


@dataclass(frozen=True)
class MapEntry:
    """An OccupancyGrid topic: message count, frames, cell sizes (m), largest map, last map."""

    topic: str
    count: int
    frames: tuple[str, ...]
    resolutions: tuple[float, ...]
    largest: MapSize
    last: MapStats | None


@dataclass(frozen=True)
class WriterRecord:
    """The ``sonarcal`` metadata record of a log sonarcal wrote (``simulate``, ``convert``): its
    fields but ``config`` (``episodes`` and ``seed`` as integers), and why the simulator config
    it stores is unreadable (None: readable, or none stored)."""

    fields: Mapping[str, str | int]
    config_error: str | None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = dict(self.fields)
        if self.config_error is not None:
            out["config_error"] = self.config_error
        return out


@dataclass(frozen=True)
class LogDamage(DamageSummary):
    """What the reader lost to damage, with the lost messages' topics and the unread bytes."""

    messages_lost_by_topic: Mapping[str, int]
    bytes_unread: int

    @property
    def found(self) -> bool:
        """Damage was found (the reader noted a problem), even if nothing was lost."""
        return bool(self.notes)

    def to_json(self) -> dict[str, Any]:
        return {
            "found": self.found,
            "chunks_lost": self.chunks_lost,
            "messages_lost": self.messages_lost,
            "messages_lost_by_topic": dict(self.messages_lost_by_topic),
            "bytes_unread": self.bytes_unread,
            "notes": list(self.notes),
        }


@dataclass(frozen=True)
class LogDescription:
    """A log or (``kind`` ``grids``) a grids file: its files and size (bytes), first message's log
    time (ISO 8601; None: no messages), duration (s), topics, what its streams hold, what it was
    written by, damage, messages out of time order, reader notices, and the ``sonarcal extract``
    command its topics make clear (None: they do not)."""

    kind: Literal["log", "grids"]
    path: str
    files: tuple[str, ...]
    size_bytes: int
    start: str | None
    duration_s: float
    topics: tuple[TopicEntry, ...]
    sensors: tuple[SensorEntry, ...]
    transducers: tuple[TransducerEntry, ...]
    empty_ring_messages: Mapping[str, int]
    odometry: tuple[OdometryEntry, ...]
    contacts: tuple[ContactEntry, ...]
    tf_static: tuple[TransformEntry, ...]
    tf_constant: tuple[TransformEntry, ...]
    maps: tuple[MapEntry, ...]
    simulated: WriterRecord | None
    damage: LogDamage
    late_messages: int
    notices: tuple[str, ...]
    extract_command: str | None

    def to_json(self) -> dict[str, Any]:
        out = _as_json(self)
        out["simulated"] = None if self.simulated is None else self.simulated.to_json()
        out["damage"] = self.damage.to_json()
        return out


# ------------------------------------------------------------------ samples, models


@dataclass(frozen=True)
class LabelCounts:
    """A samples file's cell labels: counts, the labelled fraction of all cells, the hit fraction
    of the labelled ones, labelled cells per sample (mean, max)."""

    free: int
    hit: int
    unknown: int
    labelled_fraction: float
    hit_fraction_of_labelled: float
    per_sample_mean: float
    per_sample_max: int


@dataclass(frozen=True)
class RangeSpread:
    """Smallest, median and largest of the finite readings (m)."""

    min: float
    median: float
    max: float


@dataclass(frozen=True)
class RangeBin:
    """One range bin (named ``LO–HI m``, ``too close`` or ``no echo``): its samples and labels."""

    range: str
    samples: int
    free: int
    hit: int


@dataclass(frozen=True)
class SamplesDescription:
    """A samples file: its format and writer, sample count, grid and sensor, labels, readings by
    kind, finite ranges (None: none), time span (s), per range bin, and its ``meta``'s sources,
    options and damage record as stored (damage None in files made before it was recorded)."""

    kind: ClassVar[Literal["samples"]] = "samples"
    path: str
    format_version: int | None
    sonarcal_version: str | None
    samples: int
    grid: Grid
    sensor: SensorLimits
    labels: LabelCounts
    samples_with_hit: int
    no_echo: int
    too_close: int
    ranges_m: RangeSpread | None
    time_span_s: float
    per_range_bin: tuple[RangeBin, ...]
    sources: Sequence[Mapping[str, Any]]
    options: Mapping[str, Any]
    damage: Mapping[str, Any] | None

    def to_json(self) -> dict[str, Any]:
        return _with_grid_json(self)


@dataclass(frozen=True)
class TrainingData:
    """What a model was trained on, as its file records it (None: not recorded)."""

    samples: int | None
    labelled_cells: int | None
    training_samples: int | None
    validation_samples: int | None
    test_samples: int | None
    samples_sha256: str | None
    seed: int | None


@dataclass(frozen=True)
class ModelDescription:
    """A model file: its format and writer, grid and sensor, network (hyper-parameters, ridge,
    steps), training data, and its ``meta``'s transducers, scores, baselines and run-time
    adaptations as stored (adaptation None: never adapted)."""

    kind: ClassVar[Literal["model"]] = "model"
    path: str
    format_version: int | None
    sonarcal_version: str | None
    grid: Grid
    sensor: SensorLimits
    hyper_parameters: Mapping[str, Any]
    ridge: float | None
    steps: int | None
    training_data: TrainingData
    transducers: Sequence[Mapping[str, Any]]
    scores: Mapping[str, Any]
    baselines: Mapping[str, Any]
    adaptation: Any

    def to_json(self) -> dict[str, Any]:
        return _with_grid_json(self)


@dataclass(frozen=True)
class StatsDescription:
    """A statistics file (``extract --stats``): its format and writer, the samples it sums, the
    range readings extract read (None: not recorded), its distinct (1 mm) ranges, blocks, the
    free and hit labels, the time span (s, first to last block stamp), grid and sensor, the
    largest rounding of a reading (m), and its ``meta``'s transducers, sources, extract's counts,
    options and damage record as stored."""

    kind: ClassVar[Literal["stats"]] = "stats"
    path: str
    format_version: int | None
    sonarcal_version: str | None
    samples: int
    readings: int | None
    distinct_ranges: int
    blocks: int
    free_labels: int
    hit_labels: int
    time_span_s: float
    grid: Grid
    sensor: SensorLimits
    max_shift_m: float
    transducers: Sequence[Mapping[str, Any]]
    sources: Sequence[Mapping[str, Any]]
    counts: Mapping[str, Any]
    options: Mapping[str, Any]
    damage: Mapping[str, Any] | None

    def to_json(self) -> dict[str, Any]:
        return _with_grid_json(self)


@dataclass(frozen=True)
class MapArray:
    """One array of a maps file: its ``name``, ``shape`` (rows = y, cols = x) and ``dtype``."""

    name: str
    shape: tuple[int, ...]
    dtype: str


@dataclass(frozen=True)
class MapsDescription:
    """A maps file (``convert --npz``): its format and writer, its arrays, the cell size (m), the
    odom map's ``origin`` (x, y m of cell (0, 0)'s lower-left corner; None: not stored), and its
    ``meta``'s frames, local map cells, converted readings, options and ground-truth report as
    stored (None: not recorded)."""

    kind: ClassVar[Literal["maps"]] = "maps"
    path: str
    format_version: int | None
    sonarcal_version: str | None
    arrays: tuple[MapArray, ...]
    resolution: float | None
    origin: tuple[float, float] | None
    odom_frame: str | None
    body_frame: str | None
    local_cells: int | None
    converted: int | None
    options: Mapping[str, Any]
    ground_truth: Mapping[str, Any] | None

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, **_as_json(self)}


Description = (
    LogDescription | SamplesDescription | ModelDescription | StatsDescription | MapsDescription
)
"""What :func:`sonarcal.report.info.describe` returns: one of the five."""
