"""``sonarcal extract``: (s, G_bin) samples from ROS 2 range logs (docs/extract.md).

The adapter between the log reader and the pure segmentation (:mod:`sonarcal.labels.segmentation`):
each input is streamed window by window by :mod:`sonarcal.logs.stream` (range, odometry, static
transforms, shared with ``convert``); the contact topic is interpreted here and everything fed to
the :class:`~sonarcal.labels.segmentation.SampleBuilder`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.grid import Grid
from ..core.progress import ProgressFn, no_progress
from ..core.records import Contacts, Odometry, Readings
from ..core.samples import Samples, SensorLimits, file_sha256
from ..errors import LogError
from ..logs.contacts import ContactInterpreter, check_contact_type
from ..logs.rosio import LogFile
from ..logs.stream import LogStream, StreamTotals, Window, read_logs
from ..logs.tf import StaticTree
from ..logs.topics import CONTACT_TOPIC, ODOM_TOPIC, RANGE_TOPIC
from .labelling import Footprint
from .segmentation import BuiltSamples, SampleBuilder


@dataclass(frozen=True)
class ExtractOptions:
    """What ``sonarcal extract`` was asked to do (its flags)."""

    range_topic: str = RANGE_TOPIC
    odom_topic: str = ODOM_TOPIC
    contact_topic: str = CONTACT_TOPIC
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
class _Totals:
    """What every input contributed, summed over the inputs."""

    parts: list[BuiltSamples] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    streams: StreamTotals = field(default_factory=StreamTotals)

    def add_run(self, run: _LogExtraction) -> None:
        for key, value in asdict(run.builder.counts).items():
            self.counts[key] = self.counts.get(key, 0) + value
        self.streams.add_stream(run.stream)


def _empty_contacts() -> Contacts:
    return Contacts(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0))


class _LogExtraction:
    """One input log, streamed into a :class:`SampleBuilder`."""

    def __init__(self, log: LogFile, options: ExtractOptions, tree: StaticTree):
        self.log = log
        self.options = options
        self.stream = LogStream(
            log,
            range_topic=options.range_topic,
            odom_topic=options.odom_topic,
            tree=tree,
            max_is_no_echo=options.max_is_no_echo,
            required={"contact": options.contact_topic},
        )
        contact_type = self.stream.topics["contact"].msgtype
        check_contact_type(options.contact_topic, contact_type)
        self.contacts = ContactInterpreter(
            contact_type, lambda frame: tree.pose(frame, self.stream.body)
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
        self.builder.mounts = self.stream.mounts()
        return self.builder.feed(window.readings, window.odometry, contacts)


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

    def run(log: LogFile, report: ProgressFn) -> None:
        extraction = _LogExtraction(log, options, tree)
        totals.parts.extend(extraction.run(report))
        totals.add_run(extraction)

    read_logs(paths, run, strict=options.strict, totals=totals.streams, progress=progress)
    return _result(paths, options, totals)


def _sensor_limits(streams: StreamTotals, warnings: list[str]) -> SensorLimits:
    values = list(streams.limits.values())
    sensor = SensorLimits(min(v[0] for v in values), max(v[1] for v in values), values[0][2])
    if len({v[:2] for v in values}) > 1:
        each = ", ".join(f"{k}: {v[0]:g}–{v[1]:g} m" for k, v in streams.limits.items())
        warnings.append(
            f"sensors report different limits ({each}); "
            f"the samples record {sensor.min_range:g}–{sensor.max_range:g} m"
        )
    return sensor


def _result(paths: list[Path], options: ExtractOptions, totals: _Totals) -> ExtractResult:
    streams = totals.streams
    if not streams.limits:
        inputs = ", ".join(map(str, paths))
        notes = streams.damage_notes
        damage = f" (damaged: {'; '.join(notes)})" if notes else ""
        raise LogError(f"no valid range readings on {options.range_topic} in {inputs}{damage}")
    cells = options.grid.cells
    parts = totals.parts
    time_ns = np.concatenate([p.time_ns for p in parts])
    ranges = np.concatenate([p.range_m for p in parts])
    labels = np.concatenate([p.labels for p in parts]).reshape(-1, cells, cells)
    warnings = streams.warnings("every complete sample was kept")
    sensor = _sensor_limits(streams, warnings)
    warnings += streams.frame_warnings()
    counts = totals.counts
    readings = streams.reading_counts()
    samples = Samples(
        ranges.astype(np.float32), labels, time_ns.astype(np.float64) / 1e9, options.grid, sensor
    )
    summary = {
        "samples": len(samples),
        "hits": counts.get("hits", 0),
        "free_labels": counts.get("free_labels", 0),
        "hit_labels": counts.get("hit_labels", 0),
        "readings": streams.readings,
        "no_echo": readings["no_echo"],
        "too_close": readings["too_close"],
        "max_as_no_echo": readings["max_as_no_echo"],
        "dropped": {
            "nan": readings["nan"],
            "out_of_limits": readings["out_of_limits"],
            "no_odometry": counts.get("no_odometry", 0),
            "out_of_order": streams.dropped_late,
        },
        "paths_cut_by_gaps": counts.get("paths_cut_by_gaps", 0),
        "damage": streams.damage_summary(),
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
