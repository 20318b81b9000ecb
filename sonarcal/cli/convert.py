"""``sonarcal convert``: range logs into occupancy grids (per reading, local, odom) as MCAP."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from ..core.inputs import files_named, require_distinct, same_path
from ..core.outputs import check_output
from ..logs.topics import LOCAL_MAP_TOPIC, ODOM_TOPIC, RANGE_TOPIC, SENSOR_GRID_TOPIC
from ..maps.classical import CLASSICAL
from ..maps.convert import ConvertOptions, convert_logs
from ..maps.mapfusion import AdaptSettings
from ..maps.serving import ModelSet
from ..maps.summary import ConvertSummary
from ..models.modelfile import load_model, save_model
from ._app import (
    OdomTopicOption,
    RangeTopicsOption,
    RingOption,
    app,
    dropped_rows,
    float_option,
    friendly,
    names_given,
    print_json,
    print_table,
    progress_bar,
    warn,
)


class SensorModelChoice(StrEnum):
    network = "network"
    gaussian = "gaussian"
    histogram = "histogram"
    base_rate = "base_rate"
    prior = "prior"
    cone = "cone"
    range_sensor_layer = "range-sensor-layer"
    tuned_cone = "tuned-cone"


COMPARED = tuple(m.value for m in SensorModelChoice if m is not SensorModelChoice.network)
"""What ``--compare`` takes: every sensor model but the network."""


class FusionChoice(StrEnum):
    model = "model"
    plain = "plain"


class PriorChoice(StrEnum):
    readings = "readings"
    half = "0.5"


@app.command("convert")
@friendly
def convert_command(
    logs: Annotated[
        list[Path],
        typer.Argument(
            readable=False,
            help="Logs (MCAP, rosbag2 folders, ROS 1 bags) of one recording, in order.",
        ),
    ],
    model_paths: Annotated[
        list[Path],
        typer.Option(
            "--model",
            readable=False,
            metavar="MODEL.npz",
            help="Model file written by `sonarcal train`; repeat it for `train --per-sensor`'s "
            "files, each converting the readings of the transducer it names.",
        ),
    ],
    output: Annotated[
        Path,
        typer.Option(
            "-o", "--output", readable=False, metavar="GRIDS.mcap", help="Grids file to write."
        ),
    ],
    range_topic: RangeTopicsOption = None,
    ring: RingOption = None,
    odom_topic: OdomTopicOption = ODOM_TOPIC,
    sensor_model: Annotated[
        SensorModelChoice,
        typer.Option(
            "--sensor-model",
            help="Which of the model file's sensor models makes the grids: the network, a "
            "baseline, or a classical model (tuned-cone: the cone train fitted to the samples).",
        ),
    ] = SensorModelChoice.network,
    map_cells: Annotated[
        int, typer.Option("--map-cells", min=2, max=1024, help="Cells per side of the local map.")
    ] = 64,
    adapt: Annotated[
        bool, typer.Option("--adapt", help="Adapt the network online to the fused local map.")
    ] = False,
    # the --adapt-* flags default to None, so that one given without --adapt can be refused
    adapt_learning_rate: Annotated[
        float | None,
        float_option(
            "--adapt-learning-rate",
            lo=0.0,
            help=f"Delta-rule step γ [{AdaptSettings.learning_rate:g}].",
        ),
    ] = None,
    adapt_min_confidence: Annotated[
        float | None,
        float_option(
            "--adapt-min-confidence",
            help="Train only on cells with P(occ) ≥ this or ≤ 1 − this in the map "
            f"[{AdaptSettings.min_confidence:g}].",
        ),
    ] = None,
    adapt_min_observations: Annotated[
        int | None,
        typer.Option(
            "--adapt-min-observations",
            min=1,
            help="… seen by at least this many earlier readings "
            f"[{AdaptSettings.min_observations}].",
        ),
    ] = None,
    save_model_path: Annotated[
        Path | None,
        typer.Option(
            "--save-model",
            readable=False,
            metavar="MODEL2.npz",
            help="Write the adapted model (needs --adapt).",
        ),
    ] = None,
    npz: Annotated[
        Path | None,
        typer.Option(
            "--npz", readable=False, metavar="PATH", help="Also write the final maps as arrays."
        ),
    ] = None,
    compare: Annotated[
        list[str] | None,
        typer.Option(
            "--compare",
            metavar="NAME",
            help="Also fuse a baseline or a classical model (ground-truth scores only): "
            f"{', '.join(COMPARED)} (repeat or comma-separate).",
        ),
    ] = None,
    reading_prior: Annotated[
        PriorChoice,
        typer.Option(
            "--reading-prior",
            help="What a reading's evidence is measured against: the model's mean output over "
            "these readings, or 0.5 (docs/convert.md).",
        ),
    ] = PriorChoice.readings,
    fusion: Annotated[
        FusionChoice,
        typer.Option(
            "--fusion",
            help="How the learned models' evidence enters the maps: as the model file says "
            "(only cells a reading informs, each reading weighed by how new its view is, "
            "no-echo readings skipped) or plain (every cell, every reading in full) "
            "(docs/maps.md).",
        ),
    ] = FusionChoice.model,
    temper: Annotated[
        float | None,
        float_option(
            "--temper",
            lo=0.0,
            hi=1.0,
            lo_open=True,
            help="Factor on each reading's evidence, in (0, 1] (default: the model file's).",
        ),
    ] = None,
    max_is_no_echo: Annotated[
        bool, typer.Option("--max-is-no-echo", help="Readings equal to max_range mean no echo.")
    ] = False,
    max_gap: Annotated[
        float, float_option("--max-gap", lo=0.001, help="Oldest odometry a reading may use, s.")
    ] = 1.0,
    strict: Annotated[bool, typer.Option("--strict", help="Refuse damaged logs.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Overwrite existing outputs.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Convert range readings into fused occupancy grids (view the output in Foxglove)."""
    tuning: dict[str, Any] = {
        "adapt_learning_rate": adapt_learning_rate,
        "adapt_min_confidence": adapt_min_confidence,
        "adapt_min_observations": adapt_min_observations,
    }
    given = {name: value for name, value in tuning.items() if value is not None}
    if not adapt and (given or save_model_path is not None):
        flag = next(iter(given), "save_model").replace("_", "-")
        raise typer.BadParameter("needs --adapt", param_hint=f"--{flag}")
    if adapt and (sensor_model is not SensorModelChoice.network or len(model_paths) > 1):
        raise typer.BadParameter(
            "adapts one network: it needs --sensor-model network and one --model",
            param_hint="--adapt",
        )
    compared = names_given(compare, "--compare", COMPARED)
    learned = [m for m in (sensor_model.value, *compared) if m not in CLASSICAL]
    if temper is not None and (fusion is FusionChoice.plain or not learned):
        raise typer.BadParameter(
            "tempers the model file's fusion policy: not with --fusion plain, nor with only "
            "classical models (fused as plain log-odds)",
            param_hint="--temper",
        )
    outputs = [p for p in (output, npz, save_model_path) if p is not None]
    if any(same_path(a, b) for i, a in enumerate(outputs) for b in outputs[:i]):
        raise typer.BadParameter("-o, --npz and --save-model must be different files")
    require_distinct(logs)
    for path in outputs:
        check_output(path, force=force, inputs=[*logs, *model_paths, *files_named(ring)])
    options = ConvertOptions(
        range_topic=tuple(range_topic) if range_topic else RANGE_TOPIC,
        ring=ring,
        odom_topic=odom_topic,
        sensor_model=sensor_model.value,
        map_cells=map_cells,
        adapt=adapt,
        **given,  # the others keep ConvertOptions' defaults, AdaptSettings'
        compare=compared,
        max_is_no_echo=max_is_no_echo,
        strict=strict,
        reading_prior="0.5" if reading_prior is PriorChoice.half else "readings",
        fusion="plain" if fusion is FusionChoice.plain else "model",
        temper=temper,
        max_gap_s=max_gap,
    )
    models = ModelSet.of([load_model(p) for p in model_paths], [str(p) for p in model_paths])
    with progress_bar("converting", enabled=not as_json) as progress:
        result = convert_logs(
            logs, models, output, options, force=force, npz=npz, progress=progress
        )
    if save_model_path is not None and result.adapted_model is not None:
        save_model(save_model_path, result.adapted_model, force=force)
    warn(result.warnings)
    if as_json:
        print_json(
            {
                **result.summary.to_json(),
                "npz": None if npz is None else str(npz),
                "saved_model": None if save_model_path is None else str(save_model_path),
            }
        )
        return
    print_table(f"converted {output}", _rows(result.summary))


def _rows(summary: ConvertSummary) -> list[tuple[str, Any]]:
    messages, odom = summary.messages, summary.odom_map
    rows: list[tuple[str, Any]] = [
        ("range readings", summary.readings),
        ("readings converted", summary.converted),
        ("sensors (transducers) fused", len(summary.sensors)),
        ("no-echo readings (+inf)", summary.no_echo),
        ("too-close readings (-inf)", summary.too_close),
        *dropped_rows(summary.dropped),
        ("sensor grids written", messages.get(SENSOR_GRID_TOPIC, 0)),
        ("local maps written", messages.get(LOCAL_MAP_TOPIC, 0)),
        ("odom maps written", summary.maps_written),
        (
            "odom map",
            f"{odom.width}×{odom.height} at {odom.resolution:g} m, "
            f"{odom.known_cells:,} cells known",
        ),
        ("chunks lost to damage", summary.damage.chunks_lost),
    ]
    adaptation = summary.adaptation
    if adaptation is not None:
        rows.append(
            (
                "adaptation steps",
                f"{adaptation.steps:,} on {adaptation.target_cells:,} target cells",
            )
        )
    truth = summary.ground_truth
    if truth is not None:
        drift = truth.odometry_drift
        if drift is not None:
            rows.append(
                (
                    "odometry drift at the end",
                    f"{drift.final_position_m:.3f} m, {drift.final_heading_rad:.3f} rad",
                )
            )
        for name, s in truth.models.items():
            rows.append(
                (
                    f"ground truth: {name}",
                    f"AUC {s.auc:.3f}  Brier {s.brier:.4f}  occupied called occupied "
                    f"{s.occupied_called_occupied:.3f}  free called free "
                    f"{s.free_called_free:.3f}  observed {s.observed:.3f} "
                    f"({s.cells:,} cells)",
                )
            )
    return rows
