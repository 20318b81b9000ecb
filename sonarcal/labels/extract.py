"""``sonarcal extract``: (s, G_bin) samples from range logs (docs/extract.md).

The adapter between the log reader and the pure segmentation (:mod:`sonarcal.labels.segmentation`):
each input is streamed window by window by :mod:`sonarcal.logs.stream` (range sources, odometry,
static transforms, shared with ``convert``); the contact topic is interpreted here and everything
fed to the :class:`~sonarcal.labels.segmentation.SampleBuilder`. Each transducer's samples are
labelled in its own sensor frame and pooled in time order; every sample keeps the index of its
transducer in the samples file's table (:class:`~sonarcal.core.samples.Transducer`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid
from ..core.inputs import repeated
from ..core.progress import ProgressFn, no_progress
from ..core.records import Contacts, Odometry, Readings
from ..core.ring import Ring, load_ring
from ..core.samples import Samples, SensorLimits, Transducer, file_sha256
from ..core.trainstats import TrainingStats, merge_stats
from ..errors import LogError
from ..logs.contacts import ContactInterpreter, check_contact_type
from ..logs.rosio import LOG_SUFFIXES, LogFile
from ..logs.stream import LogStream, Window, read_logs
from ..logs.tf import StaticTree
from ..logs.topics import CONTACT_TOPIC, ODOM_TOPIC, RANGE_TOPIC
from ..logs.totals import DamageSummary, Dropped, StreamTotals, add_counts
from .labelling import Footprint
from .segmentation import BuiltSamples, SampleBuilder
from .workers import LocalRunner, Outcome, Runner, probe, recordings, require_build


@dataclass(frozen=True)
class ExtractOptions:
    """What ``sonarcal extract`` was asked to do (its flags)."""

    range_topic: str | tuple[str, ...] = RANGE_TOPIC  # names or globs
    ring: str | None = None  # --ring NAME|FILE.toml
    odom_topic: str = ODOM_TOPIC
    contact_topic: str = CONTACT_TOPIC
    grid: Grid = field(default_factory=Grid)
    footprint: Footprint = "center"
    robot_radius: float = 0.25
    max_is_no_echo: bool = False
    max_gap_s: float = 1.0
    strict: bool = False

    def to_json(self) -> dict[str, Any]:
        """The flags for a samples file's meta (``ring`` only when given: older files lack it)."""
        out = asdict(self)
        out["grid"] = self.grid.to_json()
        if self.ring is None:
            del out["ring"]
        return out


@dataclass(frozen=True)
class Failure:
    """A recording that could not be extracted: its logs and why."""

    logs: str
    error: str


@dataclass(frozen=True)
class ExtractSummary:
    """What ``extract`` made and dropped (``extract --json`` is :meth:`to_json`)."""

    samples: int
    hits: int
    free_labels: int
    hit_labels: int
    readings: int
    transducers: int
    empty_readings: int
    no_echo: int
    too_close: int
    max_as_no_echo: int
    dropped: Dropped
    paths_cut_by_gaps: int
    damage: DamageSummary
    failed: tuple[Failure, ...] = ()

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["damage"] = self.damage.to_json()
        out["failed"] = [asdict(f) for f in self.failed]
        return out


Source = dict[str, str | None]  # {"path": as given, "sha256": hex, or None if unreadable}


@dataclass(frozen=True)
class ExtractResult:
    """The samples and what a user needs to know about how they were made."""

    samples: Samples
    summary: ExtractSummary
    warnings: list[str]
    sources: list[Source]


@dataclass
class RecordingTotals:
    """What the inputs of one recording (or of several, merged) contributed; picklable."""

    parts: list[BuiltSamples] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    streams: StreamTotals = field(default_factory=StreamTotals)
    transducers: list[Transducer] = field(default_factory=list)
    contact_events: int = 0
    unplaced_contacts: dict[str, int] = field(default_factory=dict)  # frame -> points
    stats: list[TrainingStats] = field(default_factory=list)
    sources: list[Source] = field(default_factory=list)  # every input file, hashed where read

    def add_run(self, run: _LogExtraction, parts: list[BuiltSamples]) -> None:
        """Count one input; its samples' sensor indices become indices into :attr:`transducers`."""
        self._add_counts(asdict(run.builder.counts))
        self.streams.merge(run.stream.totals())
        self.contact_events += run.contact_events
        add_counts(self.unplaced_contacts, run.contacts.unknown_frames)
        sensors = run.stream.sensors
        mounts = run.stream.mounts()
        table = [
            Transducer(f, sensors.transducer(i), mounts[i]) for i, f in enumerate(sensors.frames)
        ]
        self._add_parts(table, parts)

    def merge(self, other: RecordingTotals) -> None:
        """Add a later recording's totals (read elsewhere) as if its inputs had been read here."""
        self._add_counts(other.counts)
        self.streams.merge(other.streams)
        self.contact_events += other.contact_events
        add_counts(self.unplaced_contacts, other.unplaced_contacts)
        self._add_parts(other.transducers, other.parts)
        self.stats += other.stats

    def _add_counts(self, counts: dict[str, int]) -> None:
        add_counts(self.counts, counts)

    def _add_parts(self, table: list[Transducer], parts: list[BuiltSamples]) -> None:
        """``parts`` whose sensor indices index ``table``, re-indexed into :attr:`transducers`
        (a frame already known keeps its first entry)."""
        index = np.zeros(len(table), np.int64)
        for i, transducer in enumerate(table):
            known = [j for j, t in enumerate(self.transducers) if t.frame == transducer.frame]
            if not known:
                self.transducers.append(transducer)
            index[i] = known[0] if known else len(self.transducers) - 1
        self.parts += [BuiltSamples(p.time_ns, p.range_m, index[p.sensor], p.labels) for p in parts]


def _is_data(path: str | None) -> bool:
    """Whether an input file holds log data (not a rosbag2 folder's metadata or a side file)."""
    return path is not None and Path(path).suffix in LOG_SUFFIXES


def _empty_contacts() -> Contacts:
    return Contacts(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0))


class _LogExtraction:
    """One input log, streamed into a :class:`SampleBuilder`."""

    def __init__(
        self, log: LogFile, options: ExtractOptions, tree: StaticTree, ring: Ring | None
    ) -> None:
        self.log = log
        self.options = options
        self.contact_events = 0
        self.stream = LogStream(
            log,
            range_topic=options.range_topic,
            odom_topic=options.odom_topic,
            tree=tree,
            ring=ring,
            max_is_no_echo=options.max_is_no_echo,
            required={"contact": options.contact_topic},
        )
        contact_type = self.stream.topics["contact"].msgtype
        check_contact_type(options.contact_topic, contact_type)
        self.contacts = ContactInterpreter(
            contact_type,
            lambda frame: tree.pose(frame, self.stream.body),
            ring.bumpers if ring else None,
        )
        self.builder = SampleBuilder(
            options.grid,
            np.zeros((0, 3)),
            footprint=options.footprint,
            robot_radius=options.robot_radius,
            max_gap_s=options.max_gap_s,
        )
        self.decode_contact = log.decoder(options.contact_topic)

    def run(self, progress: ProgressFn) -> list[BuiltSamples]:
        out = [self._feed(window) for window in self.stream.windows(progress)]
        nothing = Readings(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64))
        still = Odometry(np.zeros(0, np.int64), np.zeros((0, 3)))
        out.append(self.builder.feed(nothing, still, _empty_contacts(), final=True))
        return out

    def _feed(self, window: Window) -> BuiltSamples:
        topic = self.options.contact_topic
        contacts = _empty_contacts()
        if topic in window.batches:
            batch = window.batches[topic]
            keep = self.stream.take(topic, batch.log_time)
            payloads = [p for p, k in zip(batch.payloads(), keep.tolist(), strict=True) if k]
            contacts = self.contacts.events(
                batch.log_time[keep].tolist(), [self.decode_contact(p) for p in payloads]
            )
            self.contact_events += contacts.time_ns.size
        self.builder.mounts = self.stream.mounts()
        return self.builder.feed(window.readings, window.odometry, contacts)


def input_sources(path: Path) -> list[Source]:
    """Each file of the input (a rosbag2 folder's, sorted) with its sha256; None for a file that
    cannot be read, and the folder itself with None when it lists no file (empty, unreadable)."""
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else []
    return [{"path": str(p), "sha256": _sha256(p)} for p in files or [path]]


def _sha256(path: Path) -> str | None:
    try:
        return file_sha256(path)
    except OSError:
        return None


def extract_recording(
    options: ExtractOptions,
    paths: list[Path],
    progress: ProgressFn = no_progress,
    *,
    stats: bool = False,
) -> RecordingTotals:
    """The samples and counts of one recording's inputs, read in order with one transform tree;
    with ``stats``, their training statistics instead of the samples.

    Raises:
        LogError: an input is not a log, lacks a topic, has an unsupported contact type or range
            source, or (with ``strict``) is damaged.
        ConfigError: a ``ring`` that is neither built in nor a valid ring file.
    """
    ring = load_ring(options.ring) if options.ring else None
    tree = StaticTree()
    totals = RecordingTotals()

    def run(log: LogFile, report: ProgressFn) -> None:
        extraction = _LogExtraction(log, options, tree, ring)
        totals.add_run(extraction, extraction.run(report))

    read_logs(paths, run, strict=options.strict, totals=totals.streams, progress=progress)
    totals.sources = [source for path in paths for source in input_sources(path)]
    if stats and totals.parts:
        limits = _sensor_limits(totals.streams, [])
        totals.stats = [TrainingStats.from_samples(_samples(totals, options.grid, limits))]
        totals.parts = []
    return totals


def extract_samples(
    paths: list[Path],
    options: ExtractOptions,
    *,
    progress: ProgressFn = no_progress,
    runner: Runner | None = None,
) -> ExtractResult:
    """Extract samples from ``paths`` (appended in order), recording by recording on ``runner``
    (default: this process); the result is the same for any runner.

    Raises:
        LogError: every recording failed (the first one's reason), or one did under ``strict``;
            or no input holds valid readings, or they hold readings but no contact event.
        ConfigError: a ``ring`` that is neither built in nor a valid ring file.
    """
    totals, failures = _run(paths, options, runner, progress, stats=False)
    summary, warnings, limits = _summary(totals, sum(p.time_ns.shape[0] for p in totals.parts))
    samples = _samples(totals, options.grid, limits)
    return ExtractResult(samples, *_failures(summary, warnings, failures), totals.sources)


@dataclass(frozen=True)
class StatsResult:
    """The training statistics and what a user needs to know about how they were made."""

    stats: TrainingStats
    summary: ExtractSummary
    warnings: list[str]
    sources: list[Source]


def extract_stats(
    paths: list[Path],
    options: ExtractOptions,
    *,
    progress: ProgressFn = no_progress,
    runner: Runner | None = None,
) -> StatsResult:
    """:func:`extract_samples`, keeping only the training statistics: each recording's samples
    become statistics where they were made (:mod:`sonarcal.core.trainstats`), so memory holds
    one recording's samples per worker. Raises as :func:`extract_samples`."""
    totals, failures = _run(paths, options, runner, progress, stats=True)
    summary, warnings, limits = _summary(totals, sum(s.n_samples for s in totals.stats))
    merged = merge_stats(totals.stats)
    stats = replace(merged, sensor=limits)
    return StatsResult(stats, *_failures(summary, warnings, failures), totals.sources)


def _run(
    paths: list[Path],
    options: ExtractOptions,
    runner: Runner | None,
    progress: ProgressFn,
    *,
    stats: bool,
) -> tuple[RecordingTotals, list[dict[str, str]]]:
    if options.ring:
        load_ring(options.ring)  # a bad ring is the run's error, not every recording's
    task = partial(extract_recording, options, stats=stats)
    runner = runner or LocalRunner()
    probes = runner.each(probe, paths)
    require_build(probes)
    groups = recordings(paths, probes)
    outcomes = runner.run(task, groups, progress)
    totals, failures = merge_outcomes(outcomes, strict=options.strict)
    totals.sources = _every_source(outcomes, runner)
    _checked(paths, options, totals)
    return totals, failures


def _every_source(outcomes: list[Outcome[RecordingTotals]], runner: Runner) -> list[Source]:
    """Every input's sources in order: a read recording's from its task, a failed one's hashed
    where the logs are (the client of a cluster may not see them)."""
    failed = [path for outcome in outcomes if outcome.value is None for path in outcome.paths]
    hashed = dict(zip(failed, runner.each(input_sources, failed), strict=True)) if failed else {}
    return [
        source
        for outcome in outcomes
        for source in (
            outcome.value.sources
            if outcome.value is not None
            else [s for path in outcome.paths for s in hashed[path]]
        )
    ]


def _failures(
    summary: ExtractSummary, warnings: list[str], failures: list[dict[str, str]]
) -> tuple[ExtractSummary, list[str]]:
    failed = tuple(Failure(f["logs"], f["error"]) for f in failures)
    told = [f"{f.logs} not extracted: {f.error}" for f in failed]
    return replace(summary, failed=failed), told + warnings


def merge_outcomes(
    outcomes: list[Outcome[RecordingTotals]], *, strict: bool
) -> tuple[RecordingTotals, list[dict[str, str]]]:
    """The recordings' totals merged in order, and the failed ones (``{"logs", "error"}``).

    Raises:
        LogError: every recording failed, or (``strict``) any did.
    """
    totals = RecordingTotals()
    failures = []
    for outcome in outcomes:
        if outcome.value is not None:
            totals.merge(outcome.value)
            continue
        failures.append({"logs": ", ".join(map(str, outcome.paths)), "error": str(outcome.error)})
        if strict or len(failures) == len(outcomes):
            raise LogError(failures[0]["error"])
    return totals, failures


def _sensor_limits(streams: StreamTotals, warnings: list[str]) -> SensorLimits:
    values = [v for per_frame in streams.limits.values() for v in per_frame]
    sensor = SensorLimits(min(v[0] for v in values), max(v[1] for v in values), values[0][2])
    if len({v[:2] for v in values}) > 1:
        each = ", ".join(
            dict.fromkeys(
                f"{k}: {v[0]:g}–{v[1]:g} m" for k, seen in streams.limits.items() for v in seen
            )
        )
        warnings.append(
            f"sensors report different limits ({each}); "
            f"the samples record {sensor.min_range:g}–{sensor.max_range:g} m"
        )
    if len({v[2] for v in values}) > 1:
        each = ", ".join(
            f"{k}: {'unknown' if math.isnan(v[2]) else f'{math.degrees(v[2]):g}°'}"
            for k, seen in streams.limits.items()
            for v in seen
        )
        warnings.append(
            f"sensors report different fields of view ({each}); the samples record the first"
        )
    warnings += sensor.warnings()
    return sensor


RING_COUNTS = ("transducers", "empty_readings")  # summary keys a one-sensor samples file omits


def _transducers(sensor: NDArray[np.int64], table: list[Transducer]) -> dict[str, Any]:
    """The samples' transducer fields: recorded when they pool several transducers (a file from
    one sensor stays the one-sensor file it always was)."""
    if len(table) < 2:
        return {}
    return {"transducer": sensor, "transducers": tuple(table)}


def _checked(paths: list[Path], options: ExtractOptions, totals: RecordingTotals) -> None:
    """Raises LogError when the inputs give nothing to learn from, saying why."""
    streams = totals.streams
    inputs = ", ".join(map(str, paths))
    if not streams.limits:
        notes = streams.damage_notes
        damage = f" (damaged: {'; '.join(notes)})" if notes else ""
        topic = options.range_topic
        topics = topic if isinstance(topic, str) else ", ".join(topic)
        raise LogError(
            f"no valid range readings on {topics} in {inputs}{damage}{_invalid(streams)}"
        )
    if not totals.contact_events:
        raise LogError(
            f"{inputs} has {streams.readings:,} range readings but no contact "
            f"event on {options.contact_topic}; extract labels a reading by the collision that "
            "ends its path, so it needs a log of driving into things (sense-and-drive)"
        )
    made = sum(p.time_ns.shape[0] for p in totals.parts) + sum(s.n_samples for s in totals.stats)
    if not made:
        no_odometry = totals.counts.get("no_odometry", 0)
        raise LogError(
            f"{inputs}: none of its {streams.readings:,} range readings made a sample ("
            f"{no_odometry:,} had no odometry on {options.odom_topic} within --max-gap "
            f"{options.max_gap_s:g} s of them): "
            + (
                "check the odometry topic"
                if no_odometry
                else "a sample is a reading, then a drive that ends in a contact event"
            )
        )


def _invalid(streams: StreamTotals) -> str:
    """Why the readings were not valid: ``": 4 NaN, 2 outside …"`` (empty without readings)."""
    if not streams.readings:
        return ""
    counts = streams.reading_counts()
    reversed_limits = (
        f", {counts['reversed_limits']:,} from messages whose min_range is above their max_range"
        if counts["reversed_limits"]
        else ""
    )
    return (
        f": of {streams.readings:,} readings, {counts['nan']:,} NaN and "
        f"{counts['out_of_limits']:,} outside their sensor's [min_range, max_range]"
        f"{reversed_limits}"
    )


def _samples(totals: RecordingTotals, grid: Grid, limits: SensorLimits) -> Samples:
    """The recordings' samples, appended in order (limits: the sensors', see _sensor_limits)."""
    parts = totals.parts
    time_ns = np.concatenate([p.time_ns for p in parts])
    ranges = np.concatenate([p.range_m for p in parts])
    sensor = np.concatenate([p.sensor for p in parts])
    labels = np.concatenate([p.labels for p in parts]).reshape(-1, grid.cells, grid.cells)
    return Samples(
        ranges.astype(np.float32),
        labels,
        time_ns.astype(np.float64) / 1e9,
        grid,
        limits,
        **_transducers(sensor, totals.transducers),
    )


def _summary(
    totals: RecordingTotals, n_samples: int
) -> tuple[ExtractSummary, list[str], SensorLimits]:
    """The summary, the warnings and the sensor limits of the merged recordings."""
    streams = totals.streams
    warnings = streams.warnings("every complete sample was kept")
    limits = _sensor_limits(streams, warnings)
    warnings += streams.frame_warnings()
    warnings += [
        f"{count:,} contact point(s) "
        + (
            f"in frame {frame!r}, which no transform places on the robot"
            if frame
            else "without a frame_id"
        )
        + ": their hits were put on the robot's edge in the direction it was driving"
        for frame, count in sorted(totals.unplaced_contacts.items())
    ]
    warnings += [
        f"{later} holds the same bytes as {first} (one log under two names): "
        "its readings are labelled twice"
        for _, first, later in repeated(
            [(s["sha256"], str(s["path"])) for s in totals.sources if _is_data(s["path"])]
        )
    ]
    counts = totals.counts
    readings = streams.reading_counts()
    summary = ExtractSummary(
        samples=n_samples,
        hits=counts.get("hits", 0),
        free_labels=counts.get("free_labels", 0),
        hit_labels=counts.get("hit_labels", 0),
        readings=streams.readings,
        transducers=len(totals.transducers),
        empty_readings=sum(streams.empty.values()) + streams.empty_messages,
        no_echo=readings["no_echo"],
        too_close=readings["too_close"],
        max_as_no_echo=readings["max_as_no_echo"],
        dropped=streams.dropped(counts.get("no_odometry", 0)),
        paths_cut_by_gaps=counts.get("paths_cut_by_gaps", 0),
        damage=streams.damage(),
    )
    return summary, warnings, limits


def samples_meta(options: ExtractOptions, result: ExtractResult | StatsResult) -> dict[str, Any]:
    """The ``meta`` of the samples (or statistics) file: sources with sha256, options, counts
    (the ring's only for several transducers, as the samples record them)."""
    summary = result.summary.to_json()
    return {
        "sources": result.sources,
        "options": options.to_json(),
        "counts": {
            k: v
            for k, v in summary.items()
            if k not in ("damage", "failed")
            and (k not in RING_COUNTS or result.summary.transducers >= 2)
        },
        "damage": summary["damage"],
        **({"failed": summary["failed"]} if summary["failed"] else {}),
    }
