"""``sonarcal info``: what a log, samples, statistics, model, maps or grids file holds."""

from __future__ import annotations

import shlex
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape
from rich.table import Table

from ..core.grid import Grid
from ..core.ring import load_ring
from ..core.samples import SensorLimits
from ..report.description import LogDamage, TransducerEntry
from ..report.info import (
    LogDescription,
    MapsDescription,
    ModelDescription,
    SamplesDescription,
    StatsDescription,
    describe,
)
from ._app import RingOption, app, friendly, print_json, print_table, stdout, warn


@app.command("info")
@friendly
def info_command(
    path: Annotated[
        Path,
        typer.Argument(
            readable=False,
            metavar="FILE",
            help="A log (.mcap, .db3, rosbag2 folder, ROS 1 .bag), samples, statistics, model, "
            "maps (convert --npz) or grids file.",
        ),
    ],
    ring: RingOption = None,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print everything as one JSON object.")
    ] = False,
) -> None:
    """Say what a file holds: a log's topics, sensors, transducers and damage; samples' labels;
    statistics' blocks and counts; a model's hyper-parameters and scores; a grids or maps file's
    maps."""
    description = describe(path, ring=load_ring(ring) if ring else None)
    if ring and isinstance(description, LogDescription) and description.extract_command:
        command = f"{description.extract_command} --ring {shlex.quote(ring)}"  # the ring it read
        description = replace(description, extract_command=command)
    if json_output:
        print_json(description.to_json())
    elif isinstance(description, SamplesDescription):
        _print_samples(description)
    elif isinstance(description, ModelDescription):
        _print_model(description)
    elif isinstance(description, StatsDescription):
        _print_stats(description)
    elif isinstance(description, MapsDescription):
        _print_maps_file(description)
    else:
        _print_log(description)


def _table(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    table = Table(title=escape(title), title_justify="left")
    for i, name in enumerate(columns):
        if i == 0:
            table.add_column(escape(name), style="bold", no_wrap=True)
        else:
            table.add_column(escape(name), justify="right")
    for row in rows:
        table.add_row(*(escape(_cell(v)) for v in row))
    stdout.print(table)


def _cell(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, int):
        return f"{value:,}"
    return str(value)


def _print_log(log: LogDescription) -> None:
    what = "grids file" if log.kind == "grids" else "log"
    print_table(f"{log.path}: a {what}", _log_rows(log))
    _table(
        "topics",
        ("topic", "type", "messages", "rate [Hz]"),
        [(t.topic, t.type, t.count, t.rate_hz) for t in log.topics],
    )
    _print_streams(log)
    _print_maps(log)
    _print_damage(log.damage)
    warn(log.notices)
    if log.simulated and log.simulated.config_error is not None:
        warn([log.simulated.config_error])
    if log.extract_command:
        stdout.print(f"to extract samples: {log.extract_command}", markup=False)


def _log_rows(log: LogDescription) -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = [
        ("files", ", ".join(log.files)),
        ("size [bytes]", log.size_bytes),
        ("start (log time)", log.start or "–"),
        ("duration [s]", log.duration_s),
    ]
    if log.simulated and (log.simulated.fields or log.simulated.config_error):
        record = log.simulated.fields
        rows.append(
            (
                "written by",
                f"sonarcal {record.get('sonarcal_version', '?')} {record.get('command', '')} "
                + " ".join(f"{k}={record[k]}" for k in ("episodes", "seed") if k in record),
            )
        )
    return rows


def _print_streams(log: LogDescription) -> None:
    if log.sensors:
        _table(
            "range sensors",
            (
                "topic",
                "frame",
                "readings",
                "limits [m]",
                "FOV [°]",
                "no echo",
                "too close",
                "invalid",
            ),
            [
                (
                    s.topic,
                    s.frame_id,
                    s.readings,
                    f"{s.min_range:g}–{s.max_range:g}",
                    round(s.field_of_view * 57.29577951308232, 1),
                    s.no_echo,
                    s.too_close,
                    s.nan + s.outside_limits,
                )
                for s in log.sensors
            ],
        )
    _print_transducers(log.transducers, log.empty_ring_messages)
    if log.odometry or log.contacts:
        _table(
            "odometry and bumpers",
            ("topic", "what", "messages"),
            [
                (o.topic, f"odometry {o.frame_id} → {o.child_frame_id}", o.count)
                for o in log.odometry
            ]
            + [(c.topic, f"contacts ({c.type})", c.count) for c in log.contacts],
        )
    if log.tf_static:
        _table(
            "static transforms (/tf_static)",
            ("child", "parent", "x [m]", "y [m]", "yaw [rad]"),
            [(t.child, t.parent, t.x, t.y, t.yaw) for t in log.tf_static],
        )
    if log.tf_constant:
        _table(
            "constant transforms on /tf (static for sonarcal)",
            ("child", "parent", "x [m]", "y [m]", "yaw [rad]"),
            [(t.child, t.parent, t.x, t.y, t.yaw) for t in log.tf_constant],
        )


def _print_transducers(
    transducers: Sequence[TransducerEntry], empty_ring_messages: Mapping[str, int]
) -> None:
    """Each range source's transducers: pose, rate, no-echo share, empty readings."""
    rows = []
    for t in transducers:
        pose, share = t.pose, t.no_echo_share
        rows.append(
            (
                t.topic,
                t.frame_id,
                "–" if pose is None else f"{pose.x:.3f}, {pose.y:.3f}",
                None if pose is None else round(pose.heading * 57.29577951308232, 1),
                t.pose_from or "nothing (body origin)",
                t.readings,
                t.rate_hz,
                None if share is None else f"{100 * share:.0f}%",
                t.empty_readings,
            )
        )
    if rows:
        _table(
            "transducers",
            ("topic", "frame", "x, y [m]", "heading [°]", "placed by", "readings", "rate [Hz]",
             "no echo", "empty"),
            rows,
        )  # fmt: skip
    for topic, count in empty_ring_messages.items():
        stdout.print(f"{topic}: {count:,} message(s) without ranges (no reading)", markup=False)


def _print_maps(log: LogDescription) -> None:
    if log.maps:
        _table(
            "occupancy grids",
            ("topic", "maps", "frame", "last size [cells]", "resolution [m]", "known"),
            [
                (
                    m.topic,
                    m.count,
                    ", ".join(m.frames),
                    "–" if m.last is None else f"{m.last.width}×{m.last.height}",
                    ", ".join(f"{r:g}" for r in m.resolutions),
                    "–" if m.last is None else f"{m.last.known_fraction:.0%}",
                )
                for m in log.maps
            ],
        )


def _print_damage(damage: LogDamage) -> None:
    if damage.found:
        lost = damage.messages_lost
        stdout.print(
            f"damage: {damage.chunks_lost:,} chunk(s) lost, "
            f"{'an unknown number of' if lost is None else f'{lost:,}'} message(s) lost",
            markup=False,
        )
        warn(damage.notes)
    else:
        stdout.print("damage: none found (every chunk was read and checked)", markup=False)


def _grid_rows(grid: Grid, sensor: SensorLimits) -> list[tuple[str, str]]:
    """The rows of an ``.npz`` file's sensor grid and limits."""
    return [
        ("grid", f"{grid.cells}×{grid.cells} cells of {grid.resolution:g} m"),
        ("sensor limits [m]", f"{sensor.min_range:g}–{sensor.max_range:g}"),
    ]


def _print_samples(samples: SamplesDescription) -> None:
    labels, ranges, grid, sensor = samples.labels, samples.ranges_m, samples.grid, samples.sensor
    print_table(
        f"{samples.path}: samples",
        [
            ("samples", samples.samples),
            *_grid_rows(grid, sensor),
            ("free labels", labels.free),
            ("hit labels", labels.hit),
            ("samples ending in a hit", samples.samples_with_hit),
            (
                "labelled cells per sample (mean, max)",
                f"{labels.per_sample_mean:.1f}, {labels.per_sample_max}",
            ),
            ("hits among labelled cells", f"{labels.hit_fraction_of_labelled:.1%}"),
            ("no-echo readings (+inf)", samples.no_echo),
            ("too-close readings (-inf)", samples.too_close),
            (
                "finite ranges [m] (min, median, max)",
                "–"
                if ranges is None
                else f"{ranges.min:.2f}, {ranges.median:.2f}, {ranges.max:.2f}",
            ),
            ("time span [s]", samples.time_span_s),
            ("sources", ", ".join(s["path"] for s in samples.sources) or "–"),
        ],
    )
    _table(
        "per range bin",
        ("range", "samples", "free labels", "hit labels"),
        [(b.range, b.samples, b.free, b.hit) for b in samples.per_range_bin],
    )


def _print_stats(stats: StatsDescription) -> None:
    grid, sensor = stats.grid, stats.sensor
    print_table(
        f"{stats.path}: statistics (extract --stats)",
        [
            ("samples", stats.samples),
            ("range readings read", stats.readings),
            ("distinct ranges (1 mm steps)", stats.distinct_ranges),
            ("blocks (for the time split)", stats.blocks),
            ("free labels", stats.free_labels),
            ("hit labels", stats.hit_labels),
            ("time span [s]", stats.time_span_s),
            *_grid_rows(grid, sensor),
            ("largest rounding of a reading [m]", stats.max_shift_m),
            ("transducers", _served(stats.transducers)),
            ("written by", f"sonarcal {stats.sonarcal_version}"),
            ("sources", ", ".join(s["path"] for s in stats.sources) or "–"),
        ],
    )
    rows = [
        (f"{key}: {part}" if isinstance(value, Mapping) else key, count)
        for key, value in stats.counts.items()
        for part, count in (value.items() if isinstance(value, Mapping) else [(key, value)])
    ]
    if rows:
        _table("what extract counted", ("count", "value"), rows)


def _print_maps_file(maps: MapsDescription) -> None:
    options, origin = maps.options, maps.origin
    print_table(
        f"{maps.path}: maps (convert --npz)",
        [
            ("converted readings", maps.converted),
            ("cell size [m]", maps.resolution),
            ("odom map origin [m]", "–" if origin is None else f"{origin[0]:.3f}, {origin[1]:.3f}"),
            ("frames (odom, body)", f"{maps.odom_frame or '–'}, {maps.body_frame or '–'}"),
            ("local map [cells]", maps.local_cells),
            ("sensor model, fusion", f"{options.get('sensor_model')}, {options.get('fusion')}"),
            ("written by", f"sonarcal {maps.sonarcal_version}"),
        ],
    )
    _table(
        "maps",
        ("array", "shape", "dtype"),
        [(a.name, "×".join(map(str, a.shape)), a.dtype) for a in maps.arrays],
    )
    scored = (maps.ground_truth or {}).get("models", {})
    if scored:
        _table(
            "the odom map against the ground truth",
            ("model", "Brier", "AUC", "observed fraction"),
            [(n, s.get("brier"), s.get("auc"), s.get("observed")) for n, s in scored.items()],
        )


def _print_model(model: ModelDescription) -> None:
    hyper, data, grid, sensor = (
        model.hyper_parameters,
        model.training_data,
        model.grid,
        model.sensor,
    )
    rows: list[tuple[str, Any]] = [
        *_grid_rows(grid, sensor),
        ("network", f"{hyper.get('hidden')} hidden units, {hyper.get('optimizer')} optimiser"),
        (
            "ridge, steps",
            f"{model.ridge:.4g}, {model.steps}" if model.ridge is not None else f"–, {model.steps}",
        ),
        ("training samples", data.samples),
        ("labelled cells", data.labelled_cells),
        (
            "training / validation / test samples",
            f"{data.training_samples:,} / {data.validation_samples:,} / {data.test_samples or 0:,}"
            if data.training_samples is not None
            else "–",
        ),
        ("serves", _served(model.transducers)),
        ("seed", data.seed),
        ("samples sha256", (data.samples_sha256 or "–")[:16]),
        ("written by", f"sonarcal {model.sonarcal_version}"),
    ]
    if model.adaptation:
        rows.append(("adapted at run time", "yes (see --json)"))
    print_table(f"{model.path}: a model", rows)
    # the test part is held out from everything (model files since format 2 have one)
    which = next((k for k in ("test", "validation", "training") if model.scores.get(k)), "")
    scores = model.scores.get(which) or {}
    if scores:
        before = " (before the run-time adaptation)" if model.adaptation else ""
        _table(
            f"{which} scores{before} (lower is better)",
            ("model", "Brier", "log-loss", "ECE"),
            [(n, s["brier"], s["log_loss"], s["ece"]) for n, s in _network_first(scores)],
        )


def _served(transducers: Sequence[Mapping[str, Any]]) -> str:
    """Which transducers a model was trained on (pooled), or that its samples did not say."""
    if not transducers:
        return "one sensor (the samples name no transducers)"
    frames = ", ".join(t["frame"] for t in transducers)
    if len(transducers) == 1:
        return f"1 transducer: {frames}"
    return f"{len(transducers)} transducers, pooled: {frames}"


def _network_first(scores: Mapping[str, Any]) -> list[tuple[str, Any]]:
    order = ["network", "gaussian", "histogram", "base_rate", "prior"]
    return sorted(scores.items(), key=lambda kv: order.index(kv[0]) if kv[0] in order else 9)
