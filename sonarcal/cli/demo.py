"""``sonarcal demo``: simulate, extract, train, evaluate, convert and plot, into one folder."""

from __future__ import annotations

import itertools
import math
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ..demo import BundleRow, DemoOptions, DemoResult, run_demo
from ..maps.mapscore import MapScores
from ..models.evaluation import ModelScores
from ._app import METRICS, app, float_option, friendly, print_json, progress_bar, stdout, warn


@app.command("demo")
@friendly
def demo_command(
    outdir: Annotated[
        Path,
        typer.Argument(
            readable=False, metavar="OUTDIR", help="Folder for everything the demo makes."
        ),
    ] = Path("sonarcal-demo"),
    episodes: Annotated[
        int, typer.Option(min=100, help="Episodes of the calibration run (random worlds).")
    ] = DemoOptions.calibration_episodes,
    test_episodes: Annotated[
        int, typer.Option(min=50, help="Episodes of the test drive (the demo world).")
    ] = DemoOptions.test_episodes,
    mapping_seconds: Annotated[
        float, float_option(lo=10.0, help="Length of the mapping drive (the demo world), s.")
    ] = DemoOptions.mapping_seconds,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite the outputs of an earlier demo in OUTDIR.")
    ] = False,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the summary as one JSON object.")
    ] = False,
) -> None:
    """Run the whole workflow on a simulated robot: calibration log, test drive, samples, model,
    evaluation, fused grids and figures (about a minute)."""
    options = DemoOptions(
        calibration_episodes=episodes, test_episodes=test_episodes, mapping_seconds=mapping_seconds
    )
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
    evaluation, maps = result.evaluation, result.maps
    return {
        "outdir": str(result.outdir),
        "seconds": seconds,
        "stage_seconds": result.seconds,
        "files": {str(result.outdir / name): what for name, what in result.files.items()},
        "evaluation": {
            "n_samples": evaluation.n_samples,
            "n_labels": evaluation.n_labels,
            "models": evaluation.models_json(),
        },
        "bundle": [row.to_json() for row in result.bundle],
        "held_out": {name: s.to_json() for name, s in result.held_out.items()},
        "maps": None if maps is None else {name: s.to_json() for name, s in maps.items()},
    }


def findings(result: DemoResult) -> list[str]:
    """What the demo measured, as sentences; a claim ("lower than", "as in the paper") is made
    only when the figures just measured support it, and otherwise the figures are stated."""
    models = result.evaluation.models
    network, gaussian = models["network"].brier, models["gaussian"].brier
    change = 1 - network / gaussian
    out = [
        f"The network's Brier score is {change:.0%} lower than the Gaussian sensor model's."
        if change > 0
        else f"The network's Brier score ({network:.4f}) is not lower than the Gaussian sensor "
        f"model's ({gaussian:.4f}) on this test drive."
    ]
    widths = [b.width_m for b in result.bundle]
    ahead = [p for b in result.bundle if (p := b.ahead_p) is not None]
    shown = ", ".join(
        f"{'–' if w is None else f'{w:.2f}'} m at {b.range_m:g} m"
        for w, b in zip(widths, result.bundle, strict=True)
    )
    widens = len(widths) > 1 and all(
        a is not None and b is not None and a < b for a, b in itertools.pairwise(widths)
    )
    below = bool(ahead) and max(ahead) < 0.5
    flat = [  # no bundle: the beam does not stand above the arc's background
        b for b in result.bundle if b.cone_p is None or b.side_p is None or b.cone_p <= b.side_p
    ]
    if widens and below and not flat:
        out.append(
            f"As in the paper's figure 4, the bundle widens with range ({shown}) and the cells in "
            f"front of the sensor stay below the prior (at most {max(ahead):.2f})."
        )
    else:
        front = f"at most {max(ahead):.2f}" if ahead else "not measured"
        bundle = (
            "no bundle stands above the background at "
            + ", ".join(f"{b.range_m:g} m ({_beam(b)})" for b in flat)
            if flat
            else f"the bundle {'widens' if widens else 'does not widen'} with range ({shown})"
        )
        out.append(
            f"Unlike the paper's figure 4, {bundle}, and the cells in front of the sensor are "
            f"{front} against the prior 0.5."
        )
    out.extend(held_out_findings(result.held_out))
    out.extend(map_findings(result.maps or {}))
    return out


def _beam(row: BundleRow) -> str:
    """The mean p in the beam against beyond 60° of it, at one range."""
    if row.cone_p is None or row.side_p is None:
        return "no cells measured"
    return f"p {row.cone_p:.2f} in the beam, {row.side_p:.2f} beside it"


def held_out_findings(scores: dict[str, ModelScores]) -> list[str]:
    """The held-out calibration samples (the protocol the models were fitted on), where the
    test drive's protocol shift (it backs off and reads the wall it hit) does not apply."""
    if "network" not in scores:
        return []
    others = {n: s for n, s in scores.items() if n not in ("network", "prior")}
    best = min(others, key=lambda n: others[n].brier)
    net = scores["network"]
    relation = "below" if net.brier < others[best].brier else "not below"
    return [
        f"On held-out calibration samples (train's test part) the network's Brier score "
        f"{net.brier:.4f} (ECE {net.ece:.3f}) is {relation} the best baseline's, {best} "
        f"{others[best].brier:.4f} (ECE {others[best].ece:.3f})."
    ]


def map_findings(maps: dict[str, MapScores]) -> list[str]:
    """The mapping drive's maps against the ground truth: "better than every other model" only
    when the network's map has the highest AUC and the lowest Brier of all of them."""
    others = {name: s for name, s in maps.items() if name != "network"}
    if "network" not in maps or not others:
        return []
    net = maps["network"]
    best_auc = max(others, key=lambda n: others[n].auc)
    best_brier = min(others, key=lambda n: others[n].brier)
    figures = (
        f"AUC {net.auc:.3f} and Brier {net.brier:.3f}; the best of the others: "
        f"{best_auc} AUC {others[best_auc].auc:.3f}, {best_brier} Brier "
        f"{others[best_brier].brier:.3f}"
    )
    wins_auc = net.auc > others[best_auc].auc
    wins_brier = net.brier < others[best_brier].brier
    if wins_auc and wins_brier:
        verdict = "is better than every other model's in AUC and in Brier"
    elif wins_auc or wins_brier:
        verdict = f"is the best in {'AUC' if wins_auc else 'Brier'} only"
    else:
        verdict = "is not better than every other model's"
    return [f"On the mapping drive's ground truth, the network's map {verdict}: {figures}."]


def _map_table(maps: dict[str, MapScores]) -> Table:
    """The mapping drive's fused map per model, scored on the ground truth."""
    table = Table(
        title="maps of the mapping drive against the ground truth (AUC: higher is better)",
        title_justify="left",
    )
    table.add_column("model", style="bold")
    for heading in ("AUC", "Brier", "occupied called occupied", "free called free"):
        table.add_column(heading, justify="right")
    for name, s in maps.items():
        table.add_row(
            name,
            f"{s.auc:.3f}",
            f"{s.brier:.4f}",
            f"{s.occupied_called_occupied:.0%}",
            f"{s.free_called_free:.0%}",
        )
    return table


def _print(result: DemoResult, seconds: float) -> None:
    report = result.evaluation
    in_beam = report.models["network"].in_beam.n_labels
    table = Table(
        title=f"evaluation on the test drive: {report.n_samples:,} samples, "
        f"{report.n_labels:,} labelled cells, {in_beam:,} in the beam (lower is better)",
        title_justify="left",
    )
    table.add_column("model", style="bold")
    for _, heading in METRICS:
        table.add_column(heading, justify="right")
    table.add_column("Brier in beam", justify="right")
    for name, scores in report.models.items():
        beam = scores.in_beam.brier
        table.add_row(
            name,
            *(f"{getattr(scores, key):.4f}" for key, _ in METRICS),
            "–" if beam is None or math.isnan(beam) else f"{beam:.4f}",
        )
    stdout.print(table)
    maps = result.maps or {}
    if maps:
        stdout.print(_map_table(maps))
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
