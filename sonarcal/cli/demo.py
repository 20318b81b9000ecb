"""``sonarcal demo``: simulate, extract, train, evaluate, convert and plot, into one folder."""

from __future__ import annotations

import itertools
import math
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ..demo import DemoOptions, DemoResult, run_demo
from ._app import app, friendly, print_json, progress_bar, stdout, warn

_METRICS = (("brier", "Brier"), ("log_loss", "log-loss"), ("ece", "ECE"))


@app.command("demo")
@friendly
def demo_command(
    outdir: Annotated[
        Path, typer.Argument(metavar="OUTDIR", help="Folder for everything the demo makes.")
    ] = Path("sonarcal-demo"),
    episodes: Annotated[
        int, typer.Option(min=100, help="Episodes of the calibration run (random worlds).")
    ] = DemoOptions.calibration_episodes,
    test_episodes: Annotated[
        int, typer.Option(min=50, help="Episodes of the test drive (the demo world).")
    ] = DemoOptions.test_episodes,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite the outputs of an earlier demo in OUTDIR.")
    ] = False,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the summary as one JSON object.")
    ] = False,
) -> None:
    """Run the whole workflow on a simulated robot: calibration log, test drive, samples, model,
    evaluation, fused grids and figures (about a minute)."""
    options = DemoOptions(calibration_episodes=episodes, test_episodes=test_episodes)
    start = time.perf_counter()
    with progress_bar("sonarcal demo", enabled=not json_output) as progress:
        result = run_demo(outdir, options, force=force, progress=progress)
    seconds = round(time.perf_counter() - start, 1)
    warn(result.warnings)
    if json_output:
        print_json(_summary(result, seconds))
        return
    _print(result, seconds)


def _summary(result: DemoResult, seconds: float) -> dict[str, Any]:
    return {
        "outdir": str(result.outdir),
        "seconds": seconds,
        "stage_seconds": result.seconds,
        "files": {str(result.outdir / name): what for name, what in result.files.items()},
        "evaluation": {k: result.evaluation[k] for k in ("n_samples", "n_labels", "models")},
        "bundle": result.bundle,
        "maps": (result.convert.get("ground_truth") or {}).get("models"),
    }


def findings(result: DemoResult) -> list[str]:
    """What the demo measured, as sentences; a claim ("lower than", "as in the paper") is made
    only when the figures just measured support it, and otherwise the figures are stated."""
    models = result.evaluation["models"]
    network, gaussian = models["network"]["brier"], models["gaussian"]["brier"]
    change = 1 - network / gaussian
    out = [
        f"The network's Brier score is {change:.0%} lower than the Gaussian sensor model's."
        if change > 0
        else f"The network's Brier score ({network:.4f}) is not lower than the Gaussian sensor "
        f"model's ({gaussian:.4f}) on this test drive."
    ]
    widths = [b["width_m"] for b in result.bundle]
    ahead = [p for b in result.bundle if (p := b["ahead_p"]) is not None]
    shown = ", ".join(
        f"{'–' if w is None else f'{w:.2f}'} m at {b['range_m']:g} m"
        for w, b in zip(widths, result.bundle, strict=True)
    )
    widens = len(widths) > 1 and all(
        a is not None and b is not None and a < b for a, b in itertools.pairwise(widths)
    )
    below = bool(ahead) and max(ahead) < 0.5
    if widens and below:
        out.append(
            f"As in the paper's figure 4, the bundle widens with range ({shown}) and the cells in "
            f"front of the sensor stay below the prior (at most {max(ahead):.2f})."
        )
    else:
        front = f"at most {max(ahead):.2f}" if ahead else "not measured"
        out.append(
            f"Unlike the paper's figure 4, the bundle {'widens' if widens else 'does not widen'} "
            f"with range ({shown}) and the cells in front of the sensor are {front} against the "
            "prior 0.5."
        )
    truth = (result.convert.get("ground_truth") or {}).get("models") or {}
    if {"network", "gaussian"} <= set(truth):
        net, gauss = truth["network"], truth["gaussian"]
        out.append(
            f"Fused into a map of the test drive and compared with the ground truth, the "
            f"network's map scores AUC {net['auc']:.3f}, Brier {net['brier']:.3f} against the "
            f"Gaussian's {gauss['auc']:.3f}, {gauss['brier']:.3f} (occupied cells called occupied "
            f"{net['occupied_called_occupied']:.0%} against "
            f"{gauss['occupied_called_occupied']:.0%}, free cells called free "
            f"{net['free_called_free']:.0%} against {gauss['free_called_free']:.0%})."
        )
    return out


def _print(result: DemoResult, seconds: float) -> None:
    report = result.evaluation
    in_beam = report["models"]["network"]["in_beam"]["n_labels"]
    table = Table(
        title=f"evaluation on the test drive: {report['n_samples']:,} samples, "
        f"{report['n_labels']:,} labelled cells, {in_beam:,} in the beam (lower is better)",
        title_justify="left",
    )
    table.add_column("model", style="bold")
    for _, heading in _METRICS:
        table.add_column(heading, justify="right")
    table.add_column("Brier in beam", justify="right")
    for name, scores in report["models"].items():
        beam = scores["in_beam"]["brier"]
        table.add_row(
            name,
            *(f"{scores[key]:.4f}" for key, _ in _METRICS),
            "–" if beam is None or math.isnan(beam) else f"{beam:.4f}",
        )
    stdout.print(table)
    for sentence in findings(result):
        stdout.print(sentence, markup=False)
    files = Table(title=f"made in {result.outdir}/ in {seconds:.0f} s", title_justify="left")
    files.add_column("file", style="bold")
    files.add_column("what")
    for name, what in result.files.items():
        files.add_row(name, what)
    stdout.print(files)
    out = result.outdir
    stdout.print(
        f"Next: open {out / 'fig4.png'} (the learned model) and {out / 'map.png'}; open "
        f"{out / 'grids.mcap'} in Foxglove (3D panel, display frame map, topics "
        "/sonarcal/map, /sonarcal/local_map and /ground_truth/map); `sonarcal info` on any of "
        "the files says what it holds.",
        markup=False,
    )
