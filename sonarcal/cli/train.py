"""`sonarcal train`: fit the RBF network and the baselines on a samples file, write a model file."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from enum import StrEnum
from functools import partial
from pathlib import Path
from typing import Annotated, Any

import typer

from ..core.inputs import require_distinct
from ..core.outputs import check_output
from ..core.samples import Samples, file_sha256, load_samples
from ..core.trainstats import file_kind, load_training_stats
from ..errors import InputError
from ..models.modelfile import TrainedModel, save_model
from ..models.network import Optimizer
from ..models.training import train_model, train_model_stats
from ..models.trainsummary import TrainSummary
from ._app import app, float_option, friendly, print_json, print_table, progress_bar, warn


class OptimizerChoice(StrEnum):
    fast = "fast"
    delta = "delta"


_SCORED_ON = {
    "test": "the test part, held out from every fit and choice",
    "validation": "the validation part (the network chose its ridge and stop on it)",
    "training": "the training part (every model was fitted on it)",
}


@app.command("train")
@friendly
def train_command(
    inputs: Annotated[
        list[Path],
        typer.Argument(
            readable=False,
            metavar="SAMPLES.npz...",
            help="Samples or statistics files (`extract [--stats]`); several merge exactly.",
        ),
    ],
    *,
    output: Annotated[
        Path, typer.Option("--output", "-o", readable=False, help="Model file to write.")
    ],
    hidden: Annotated[
        int,
        typer.Option(
            min=4,
            max=256,
            help="Gaussian hidden units (two sit at ±inf; the fast fit's memory grows with their "
            "square: docs/models.md).",
        ),
    ] = 20,
    optimizer: Annotated[
        OptimizerChoice,
        typer.Option(
            help="fast: exact least squares + BFGS on the widths; delta: the paper's rule."
        ),
    ] = OptimizerChoice.fast,
    seed: Annotated[int, typer.Option(min=0, help="Seed for everything random.")] = 0,
    learn_centres: Annotated[
        bool, typer.Option("--learn-centres", help="Learn the centres as well as the widths.")
    ] = False,
    epochs: Annotated[
        int | None,
        typer.Option(help="Most width steps (fast, default 200) or passes (delta, default 40)."),
    ] = None,
    learning_rate: Annotated[
        float | None,
        float_option(
            help="Delta-rule learning rate (default 0.002; halved after each epoch that does "
            "not lower the validation loss)."
        ),
    ] = None,
    validation_fraction: Annotated[
        float,
        float_option(
            help="Last fraction (by time) of the samples before the test part, on which the "
            "network chooses its ridge and stops early."
        ),
    ] = 0.2,
    test_fraction: Annotated[
        float,
        float_option(
            help="Last fraction of the samples (by time) held out from every fit and choice, "
            "for the summary's scores (0: none)."
        ),
    ] = 0.2,
    per_sensor: Annotated[
        bool,
        typer.Option(
            "--per-sensor",
            help="One model per transducer from its own samples, each to OUTPUT's name with the "
            "transducer's frame (ring.npz -> ring.sonar_0.npz, ...). Default: one model of every "
            "transducer's samples pooled (maps better on the map benchmark: docs/maps.md).",
        ),
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the summary as one JSON object.")
    ] = False,
) -> None:
    """Train the paper's RBF network (and the gaussian, histogram, base-rate, prior baselines)."""
    chosen: Optimizer = "delta" if optimizer is OptimizerChoice.delta else "fast"
    if learning_rate is not None and chosen == "fast":
        raise typer.BadParameter(
            "is the delta rule's step: give --optimizer delta (fast solves the weights exactly)",
            param_hint="--learning-rate",
        )
    require_distinct(inputs)
    if not per_sensor:  # --per-sensor writes OUTPUT's name with each transducer's frame
        check_output(output, force=force, inputs=inputs)
    fit = partial(
        train_model,
        hidden=hidden,
        optimizer=chosen,
        seed=seed,
        learn_centres=learn_centres,
        epochs=epochs,
        learning_rate=learning_rate,
        validation_fraction=validation_fraction,
        test_fraction=test_fraction,
    )
    one_samples_file = len(inputs) == 1 and file_kind(inputs[0]) == "samples"
    if per_sensor:
        if not one_samples_file:
            raise InputError(
                "--per-sensor trains on one samples file (statistics pool the transducers)"
            )
        _train_per_sensor(inputs[0], output, fit, force=force, json_output=json_output)
        return
    start = time.perf_counter()
    if one_samples_file:
        with progress_bar(f"training ({optimizer.value})") as progress:
            model = fit(
                load_samples(inputs[0]), samples_sha256=file_sha256(inputs[0]), progress=progress
            )
    else:
        if chosen == "delta":
            raise InputError(
                "the delta rule trains on the samples themselves, one at a time: give it one "
                "samples file (not statistics, not several files), or use --optimizer fast"
            )
        stats, sources, warnings = load_training_stats(inputs)
        warn(warnings)
        with progress_bar("training (fast, from statistics)") as progress:
            model = train_model_stats(
                stats,
                hidden=hidden,
                seed=seed,
                learn_centres=learn_centres,
                epochs=epochs,
                validation_fraction=validation_fraction,
                test_fraction=test_fraction,
                inputs=sources,
                progress=progress,
            )
    seconds = time.perf_counter() - start
    save_model(output, model, force=force)
    warn(model.sensor.warnings())
    summary = TrainSummary.of(model, output, seconds)
    if json_output:
        print_json(summary.to_json())
        return
    print_table("sonarcal train", _rows(summary))


def per_sensor_outputs(output: Path, samples: Samples, source: Path) -> list[tuple[Path, Samples]]:
    """Each transducer's model file (``output``'s name with its frame) and samples."""
    parts = samples.per_transducer()
    if not parts:
        raise InputError(
            f"--per-sensor: {source} holds one sensor's samples (it names no transducers), so "
            "there is nothing to train per sensor: train it without --per-sensor"
        )
    return [
        (output.with_name(f"{output.stem}.{part.transducers[0].frame}{output.suffix}"), part)
        for part in parts
    ]


def _train_per_sensor(
    source: Path,
    output: Path,
    fit: Callable[..., TrainedModel],
    *,
    force: bool,
    json_output: bool,
) -> None:
    """``train --per-sensor``: every output checked first, then one model per transducer."""
    jobs = per_sensor_outputs(output, load_samples(source), source)
    for path, _ in jobs:
        check_output(path, force=force, inputs=[source])
    digest = file_sha256(source)
    summaries = []
    for path, part in jobs:
        frame = part.transducers[0].frame
        start = time.perf_counter()
        with progress_bar(f"training {frame}") as progress:
            model = fit(part, samples_sha256=digest, progress=progress)
        save_model(path, model, force=force)
        warn(model.sensor.warnings())
        summaries.append(TrainSummary.of(model, path, time.perf_counter() - start, frame))
    if json_output:
        print_json({"models": [summary.to_json() for summary in summaries]})
        return
    for summary in summaries:
        print_table(f"sonarcal train: {summary.transducer}", _rows(summary))


def _rows(summary: TrainSummary) -> list[tuple[str, Any]]:
    """The printed summary: the split, what training chose, and the least flattering scores."""
    split = f"{summary.n_train:,} / {summary.n_validation:,} / {summary.n_test:,}"
    rows: list[tuple[str, Any]] = [
        ("output", summary.output),
        ("samples", summary.n_samples),
        ("labelled cells", summary.n_labels),
        ("training / validation / test samples", split),
        ("optimizer", f"{summary.optimizer}, {summary.hidden} hidden units"),
        ("steps", summary.steps),
        ("ridge", summary.ridge),
        ("best validation loss", summary.validation_loss or "– (no validation part)"),
        ("seconds", summary.seconds),
    ]
    fusion = summary.fusion
    if fusion is not None:
        pooled = summary.transducers
        rows.append(
            (
                "fusion policy (convert applies it)",
                f"{fusion.mask_cells} cells informed ({fusion.bin_width:g} m range bins), "
                f"temper {fusion.temper:g}"
                + (f" ({pooled} transducers pooled)" if pooled > 1 else ""),
            )
        )
    # the test part is held out from everything; the validation part chose the ridge and the stop
    which = next(key for key in ("test", "validation", "training") if summary.scores(key))
    scores = summary.scores(which) or {}
    rows.append(("scores on", _SCORED_ON[which]))
    rows.append(("labelled cells in the beam", scores["network"].in_beam.n_labels))
    for name, values in scores.items():
        rows.append(
            (
                f"{which} {name}",
                f"Brier {values.brier:.4f}  log-loss {values.log_loss:.4f}  "
                f"ECE {values.ece:.4f}  in beam: Brier {_score(values.in_beam.brier)}",
            )
        )
    return rows


def _score(value: float | None) -> str:
    return "–" if value is None or math.isnan(value) else f"{value:.4f}"
