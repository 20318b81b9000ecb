"""`sonarcal train`: fit the RBF network and the baselines on a samples file, write a model file."""

from __future__ import annotations

import time
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from ..core.outputs import check_output
from ..core.samples import file_sha256, load_samples
from ..models.modelfile import save_model
from ..models.training import train_model
from ._app import app, friendly, print_json, print_table, progress_bar


class OptimizerChoice(StrEnum):
    fast = "fast"
    delta = "delta"


@app.command("train")
@friendly
def train_command(
    samples_path: Annotated[
        Path,
        typer.Argument(metavar="SAMPLES.npz", help="Samples file written by `sonarcal extract`."),
    ],
    *,
    output: Annotated[Path, typer.Option("--output", "-o", help="Model file to write.")],
    hidden: Annotated[int, typer.Option(help="Gaussian hidden units (two sit at ±inf).")] = 20,
    optimizer: Annotated[
        OptimizerChoice,
        typer.Option(
            help="fast: exact least squares + BFGS on the widths; delta: the paper's rule."
        ),
    ] = OptimizerChoice.fast,
    seed: Annotated[int, typer.Option(help="Seed for everything random.")] = 0,
    learn_centres: Annotated[
        bool, typer.Option("--learn-centres", help="Learn the centres as well as the widths.")
    ] = False,
    epochs: Annotated[
        int | None,
        typer.Option(help="Most width steps (fast, default 200) or passes (delta, default 40)."),
    ] = None,
    learning_rate: Annotated[
        float | None,
        typer.Option(
            help="Delta-rule learning rate (default 0.002; halved after each epoch that does "
            "not lower the validation loss)."
        ),
    ] = None,
    validation_fraction: Annotated[
        float, typer.Option(help="Last fraction of the samples (by time) held out for validation.")
    ] = 0.2,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the summary as one JSON object.")
    ] = False,
) -> None:
    """Train the paper's RBF network (and the gaussian, histogram, prior baselines)."""
    check_output(output, force=force)
    samples = load_samples(samples_path)
    digest = file_sha256(samples_path)
    start = time.perf_counter()
    with progress_bar(f"training ({optimizer.value})") as progress:
        model = train_model(
            samples,
            hidden=hidden,
            optimizer="delta" if optimizer is OptimizerChoice.delta else "fast",
            seed=seed,
            learn_centres=learn_centres,
            epochs=epochs,
            learning_rate=learning_rate,
            validation_fraction=validation_fraction,
            samples_sha256=digest,
            progress=progress,
        )
    seconds = time.perf_counter() - start
    save_model(output, model, force=force)
    summary = _summary(model.meta, output, seconds)
    if json_output:
        print_json(summary)
        return
    rows: list[tuple[str, Any]] = [
        ("output", str(output)),
        ("samples", summary["n_samples"]),
        ("labelled cells", summary["n_labels"]),
        ("training / validation samples", f"{summary['n_train']:,} / {summary['n_validation']:,}"),
        ("optimizer", f"{summary['optimizer']}, {summary['hidden']} hidden units"),
        ("steps", summary["steps"]),
        ("ridge", summary["ridge"]),
        ("best validation loss", summary["validation_loss"] or "– (no validation part)"),
        ("seconds", summary["seconds"]),
    ]
    scores = summary["validation"] or summary["training"]
    which = "validation" if summary["validation"] else "training"
    for name, values in scores.items():
        rows.append(
            (
                f"{which} {name}",
                f"Brier {values['brier']:.4f}  log-loss {values['log_loss']:.4f}  "
                f"ECE {values['ece']:.4f}",
            )
        )
    print_table("sonarcal train", rows)


def _summary(meta: dict[str, Any], output: Path, seconds: float) -> dict[str, Any]:
    net = meta["network"]
    return {
        "output": str(output),
        "n_samples": meta["n_samples"],
        "n_labels": meta["n_labels"],
        "n_train": net["n_train"],
        "n_validation": net["n_validation"],
        "optimizer": net["hyper_parameters"]["optimizer"],
        "hidden": net["hyper_parameters"]["hidden"],
        "steps": net["steps"],
        "ridge": net["ridge"],
        "validation_loss": net["best_validation_loss"],
        "seconds": round(seconds, 3),
        "training": meta["scores"]["training"],
        "validation": meta["scores"]["validation"],
    }
