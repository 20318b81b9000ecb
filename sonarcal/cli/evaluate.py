"""`sonarcal evaluate`: Brier, log-loss and ECE of a model and its baselines on a samples file."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ..core.samples import load_samples
from ..models.evaluation import Evaluation, evaluate_model
from ..models.modelfile import load_model
from ..models.served import served_samples
from ._app import METRICS, app, friendly, print_json, stdout, warn


@app.command("evaluate")
@friendly
def evaluate_command(
    model_path: Annotated[
        Path,
        typer.Argument(
            readable=False, metavar="MODEL.npz", help="Model file written by `sonarcal train`."
        ),
    ],
    samples_path: Annotated[
        Path,
        typer.Argument(readable=False, metavar="SAMPLES.npz", help="Samples file to score it on."),
    ],
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the scores as one JSON object.")
    ] = False,
) -> None:
    """Score the network and the gaussian, histogram, base-rate and prior baselines, overall, in
    the beam (the sensor's field of view) and per range bin."""
    model = load_model(model_path)
    samples = load_samples(samples_path)
    limits = (samples.sensor.min_range, samples.sensor.max_range)
    if limits != (model.sensor.min_range, model.sensor.max_range):
        warn(
            [
                f"the samples' sensor limits [{limits[0]}, {limits[1]}] m differ from the model's "
                f"[{model.sensor.min_range}, {model.sensor.max_range}] m; readings outside the "
                "model's limits are clipped onto them"
            ]
        )
    samples, notes = served_samples(samples, model, str(model_path))
    warn(notes)
    report = evaluate_model(model, samples)
    if json_output:
        print_json(report.to_json())
        return
    _print_report(report, samples_path)


def _number(value: float | None) -> str:
    return "–" if value is None else f"{value:.4f}"


def _print_report(report: Evaluation, samples_path: Path) -> None:
    models = list(report.models)
    overall = Table(
        title=f"{samples_path}: {report.n_samples:,} samples, {report.n_labels:,} labelled "
        "cells (lower is better)",
        title_justify="left",
    )
    overall.add_column("model", style="bold")
    for _, heading in METRICS:
        overall.add_column(heading, justify="right")
    for name, scores in report.models.items():
        overall.add_row(name, *(_number(getattr(scores, key)) for key, _ in METRICS))
    stdout.print(overall)
    _print_in_beam(report)
    for key, heading in METRICS:
        table = Table(title=f"{heading} per range bin", title_justify="left")
        table.add_column("range", style="bold")
        table.add_column("samples", justify="right")
        table.add_column("labels", justify="right")
        for name in models:
            table.add_column(name, justify="right")
        for row in report.per_range_bin:
            values = [
                None if (s := row.models[name]) is None else getattr(s, key) for name in models
            ]
            table.add_row(
                row.range, f"{row.n_samples:,}", f"{row.n_labels:,}", *map(_number, values)
            )
        stdout.print(table)


def _print_in_beam(report: Evaluation) -> None:
    n_labels = report.models["network"].in_beam.n_labels
    table = Table(
        title=f"in the beam (cells in the sensor's field of view): {n_labels:,} labelled cells",
        title_justify="left",
    )
    table.add_column("model", style="bold")
    for _, heading in METRICS:
        table.add_column(heading, justify="right")
    for name, scores in report.models.items():
        beam = scores.in_beam
        table.add_row(name, *(_number(_finite(getattr(beam, key))) for key, _ in METRICS))
    stdout.print(table)


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None
