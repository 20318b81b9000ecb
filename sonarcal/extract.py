"""``sonarcal extract``: (s, G_bin) samples from ROS 2 range logs (docs/extract.md).

The adapter between the log reader (:mod:`sonarcal.rosio`) and the pure segmentation
(:mod:`sonarcal.paths`): it streams each input window by window, decodes the range, odometry,
contact and static-transform topics, and feeds the :class:`~sonarcal.paths.SampleBuilder`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .contacts import ContactInterpreter, check_contact_type
from .errors import LogError
from .grid import Grid
from .labelling import Footprint
from .logstreams import RangeFilter, add_static_transforms, decode_odometry, decode_ranges
from .paths import BuiltSamples, Contacts, Odometry, Readings, SampleBuilder
from .reporting import ProgressFn, no_progress
from .rosio import Damage, LogFile, open_log, require_topics
from .samples import Samples, SensorLimits, file_sha256
from .tftree import StaticTree

TF_STATIC = "/tf_static"


@dataclass(frozen=True)
class ExtractOptions:
    """What ``sonarcal extract`` was asked to do (its flags)."""

    range_topic: str = "/sonar/range"
    odom_topic: str = "/odom"
    contact_topic: str = "/bumper/contact"
    grid: Grid = field(default_factory=Grid)
    footprint: Footprint = "center"
    robot_radius: float = 0.25
    max_is_no_echo: bool = False
    max_gap_s: float = 1.0
    strict: bool = False

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["grid"] = self.grid.to_json()
        return out


@dataclass
class ExtractResult:
    """The samples and what a user needs to know about how they were made."""

    samples: Samples
    summary: dict[str, Any]
    warnings: list[str]


@dataclass
class _Sensors:
    """Sensor frames seen in Range messages, each with its mount in the body frame."""

    frames: list[str] = field(default_factory=list)
    mounts: list[NDArray[np.float64] | None] = field(default_factory=list)
    limits: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    def index(self, frame_ids: NDArray[np.str_]) -> NDArray[np.int64]:
        names, inverse = np.unique(frame_ids, return_inverse=True)
        lookup = []
        for name in names.tolist():
            if name not in self.frames:
                self.frames.append(name)
                self.mounts.append(None)
            lookup.append(self.frames.index(name))
        return np.asarray(lookup, dtype=np.int64)[inverse]

    def resolve(self, tree: StaticTree, body: str) -> NDArray[np.float64]:
        """(s, 3) mounts; frames without a transform yet are the identity (retried later)."""
        for i, frame in enumerate(self.frames):
            if self.mounts[i] is None:
                self.mounts[i] = tree.pose(frame, body)
        return np.array([np.zeros(3) if m is None else m for m in self.mounts]).reshape(-1, 3)


@dataclass
class _Totals:
    """What every input contributed, summed over the inputs."""

    parts: list[BuiltSamples] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    limits: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    filters: list[RangeFilter] = field(default_factory=list)
    unmounted: set[str] = field(default_factory=set)
    readings: int = 0
    late_messages: int = 0
    dropped_late: int = 0
    chunks_lost: int = 0
    messages_lost: int = 0
    messages_lost_unknown: bool = False
    damage_notes: list[str] = field(default_factory=list)

    def add_run(self, run: _LogExtraction) -> None:
        for key, value in asdict(run.builder.counts).items():
            self.counts[key] = self.counts.get(key, 0) + value
        self.filters.append(run.filter)
        self.dropped_late += run.dropped_late
        for name, value in run.sensors.limits.items():
            self.limits.setdefault(name, value)
        frames = zip(run.sensors.frames, run.sensors.mounts, strict=True)
        self.unmounted |= {frame for frame, mount in frames if mount is None}

    def add_damage(self, damage: Damage) -> None:
        self.damage_notes.extend(damage.notes)
        self.chunks_lost += damage.chunks_lost
        if damage.messages_lost is None:
            self.messages_lost_unknown = True
        else:
            self.messages_lost += damage.messages_lost


def _empty_contacts() -> Contacts:
    return Contacts(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0))


def _newer(time_ns: NDArray[np.int64], watermark: int) -> NDArray[np.bool_]:
    """Messages not older than what this stream already fed (out-of-order ones are dropped)."""
    return time_ns >= watermark


class _LogExtraction:
    """One input log, streamed into a :class:`SampleBuilder`."""

    def __init__(self, log: LogFile, options: ExtractOptions, tree: StaticTree, totals: _Totals):
        self.log = log
        self.options = options
        self.tree = tree
        self.totals = totals
        topics = require_topics(
            log,
            {
                "range": options.range_topic,
                "odometry": options.odom_topic,
                "contact": options.contact_topic,
            },
        )
        check_contact_type(options.contact_topic, topics["contact"].msgtype)
        self.body = "base_link"
        self.body_known = False
        self.sensors = _Sensors()
        self.filter = RangeFilter(max_is_no_echo=options.max_is_no_echo)
        self.contacts = ContactInterpreter(
            topics["contact"].msgtype, lambda frame: tree.pose(frame, self.body)
        )
        self.builder = SampleBuilder(
            options.grid,
            np.zeros((0, 3)),
            footprint=options.footprint,
            robot_radius=options.robot_radius,
            max_gap_s=options.max_gap_s,
        )
        self.stores = {
            topic: log.typestore_for(topic) for topic in (options.range_topic, options.odom_topic)
        }
        self.watermarks = {
            options.range_topic: -1,
            options.odom_topic: -1,
            options.contact_topic: -1,
        }
        self.dropped_late = 0

    def run(self, progress: ProgressFn) -> list[BuiltSamples]:
        o = self.options
        wanted = [o.range_topic, o.odom_topic, o.contact_topic]
        if TF_STATIC in self.log.topics():
            wanted.append(TF_STATIC)
            tf_decode = self.log.decoder(TF_STATIC)
        out = []
        for window in self.log.iter_windows(wanted, progress=progress):
            if TF_STATIC in window:
                add_static_transforms(
                    self.tree, [tf_decode(p) for p in window[TF_STATIC].payloads()]
                )
            out.append(self._feed(window, final=False))
        out.append(self._feed({}, final=True))
        self.totals.late_messages += self.log.late_messages
        return out

    def _take(self, topic: str, time_ns: NDArray[np.int64]) -> NDArray[np.bool_]:
        keep = _newer(time_ns, self.watermarks[topic])
        self.dropped_late += int(np.count_nonzero(~keep))
        if keep.any():
            self.watermarks[topic] = int(time_ns[keep].max())
        return keep

    def _feed(self, window: dict[str, Any], *, final: bool) -> BuiltSamples:
        o = self.options
        odometry = Odometry(np.zeros(0, np.int64), np.zeros((0, 3)))
        if o.odom_topic in window:
            batch = decode_odometry(window[o.odom_topic], self.stores[o.odom_topic])
            keep = self._take(o.odom_topic, batch.time_ns)
            odometry = Odometry(batch.time_ns[keep], batch.pose[keep])
            if not self.body_known and batch.child_frame_id.size:
                self.body = str(batch.child_frame_id[0]).lstrip("/") or "base_link"
                self.body_known = True
        readings = Readings(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64))
        if o.range_topic in window:
            ranges = decode_ranges(window[o.range_topic], self.stores[o.range_topic])
            self.totals.readings += ranges.time_ns.size
            valid, values = self.filter.apply(ranges)
            keep = valid & self._take(o.range_topic, ranges.time_ns)
            sensor = self.sensors.index(ranges.frame_id[keep])
            for name, lo, hi, fov in zip(
                ranges.frame_id[keep].tolist(),
                ranges.min_range[keep].tolist(),
                ranges.max_range[keep].tolist(),
                ranges.field_of_view[keep].tolist(),
                strict=True,
            ):
                self.sensors.limits.setdefault(name, (lo, hi, fov))
            readings = Readings(ranges.time_ns[keep], values[keep], sensor)
        contacts = _empty_contacts()
        if o.contact_topic in window:
            batch_c = window[o.contact_topic]
            keep = self._take(o.contact_topic, batch_c.log_time)
            decode = self.log.decoder(o.contact_topic)
            payloads = [p for p, k in zip(batch_c.payloads(), keep.tolist(), strict=True) if k]
            contacts = self.contacts.events(
                batch_c.log_time[keep].tolist(), [decode(p) for p in payloads]
            )
        self.builder.mounts = self.sensors.resolve(self.tree, self.body)
        return self.builder.feed(readings, odometry, contacts, final=final)


def _sources(path: Path) -> list[dict[str, str]]:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    return [{"path": str(p), "sha256": file_sha256(p)} for p in files]


def extract_samples(
    paths: list[Path], options: ExtractOptions, *, progress: ProgressFn = no_progress
) -> ExtractResult:
    """Extract samples from ``paths`` (appended in order).

    Raises:
        LogError: an input is not a log, lacks a topic, has an unsupported contact type, or (with
            ``strict``) is damaged.
    """
    tree = StaticTree()
    totals = _Totals()
    sizes = [_size(p) for p in paths]
    for index, path in enumerate(paths):
        offset = sum(sizes[:index])

        def report(done: float, total: float, status: str = "", base: float = offset) -> None:
            progress(base + done, float(sum(sizes)), status)

        with open_log(path) as log:
            run = _LogExtraction(log, options, tree, totals)
            totals.parts.extend(run.run(report))
            damage = log.damage
        if damage.data_lost and options.strict:
            raise LogError(f"{path} is damaged ({'; '.join(damage.notes)}); --strict refuses it")
        totals.add_damage(damage)
        totals.add_run(run)
    return _result(paths, options, totals)


def _size(path: Path) -> float:
    if path.is_dir():
        return float(sum(p.stat().st_size for p in path.rglob("*") if p.is_file()))
    return float(path.stat().st_size) if path.exists() else 0.0


def _sensor_limits(totals: _Totals, warnings: list[str]) -> SensorLimits:
    values = list(totals.limits.values())
    sensor = SensorLimits(min(v[0] for v in values), max(v[1] for v in values), values[0][2])
    if len({v[:2] for v in values}) > 1:
        each = ", ".join(f"{k}: {v[0]:g}–{v[1]:g} m" for k, v in totals.limits.items())
        warnings.append(
            f"sensors report different limits ({each}); "
            f"the samples record {sensor.min_range:g}–{sensor.max_range:g} m"
        )
    return sensor


def _result(paths: list[Path], options: ExtractOptions, totals: _Totals) -> ExtractResult:
    if not totals.limits:
        inputs = ", ".join(map(str, paths))
        damage = f" (damaged: {'; '.join(totals.damage_notes)})" if totals.damage_notes else ""
        raise LogError(f"no valid range readings on {options.range_topic} in {inputs}{damage}")
    cells = options.grid.cells
    parts = totals.parts
    time_ns = np.concatenate([p.time_ns for p in parts])
    ranges = np.concatenate([p.range_m for p in parts])
    labels = np.concatenate([p.labels for p in parts]).reshape(-1, cells, cells)
    warnings: list[str] = []
    if totals.damage_notes:
        lost = (
            "an unknown number of" if totals.messages_lost_unknown else f"{totals.messages_lost:,}"
        )
        warnings.append(
            f"damaged input: {totals.chunks_lost} chunk(s) and {lost} message(s) lost; "
            "every complete sample was kept"
        )
        warnings.extend(totals.damage_notes)
    sensor = _sensor_limits(totals, warnings)
    for frame in sorted(totals.unmounted):
        warnings.append(
            f"no /tf_static transform places sensor frame '{frame}' on the robot; "
            "assumed at the body origin facing forward"
        )
    if totals.dropped_late:
        warnings.append(
            f"{totals.dropped_late} message(s) older than ones already read on their topic "
            "were dropped"
        )
    filters, counts = totals.filters, totals.counts
    samples = Samples(
        ranges.astype(np.float32), labels, time_ns.astype(np.float64) / 1e9, options.grid, sensor
    )
    summary = {
        "samples": len(samples),
        "hits": counts.get("hits", 0),
        "free_labels": counts.get("free_labels", 0),
        "hit_labels": counts.get("hit_labels", 0),
        "readings": totals.readings,
        "no_echo": sum(f.no_echo for f in filters),
        "too_close": sum(f.too_close for f in filters),
        "max_as_no_echo": sum(f.max_as_no_echo for f in filters),
        "dropped": {
            "nan": sum(f.nan for f in filters),
            "out_of_limits": sum(f.out_of_limits for f in filters),
            "no_odometry": counts.get("no_odometry", 0),
            "out_of_order": totals.dropped_late,
        },
        "paths_cut_by_gaps": counts.get("paths_cut_by_gaps", 0),
        "damage": {
            "chunks_lost": totals.chunks_lost,
            "messages_lost": None if totals.messages_lost_unknown else totals.messages_lost,
            "notes": totals.damage_notes,
        },
    }
    return ExtractResult(samples, summary, warnings)


def samples_meta(
    paths: list[Path], options: ExtractOptions, result: ExtractResult
) -> dict[str, Any]:
    """The ``meta`` of the samples file: sources with sha256, options, counts."""
    return {
        "sources": [source for path in paths for source in _sources(path)],
        "options": options.to_json(),
        "counts": {k: v for k, v in result.summary.items() if k != "damage"},
        "damage": result.summary["damage"],
    }
