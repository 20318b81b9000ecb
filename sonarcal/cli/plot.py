"""``sonarcal plot``: the learned model as the paper's figure 4, and the other figures a user wants.

Which figure follows from the inputs, or ``--kind``: a model alone gives figure 4; ``--samples``
the reliability diagram; ``--log`` a simulated log's world; ``--grids`` a fused map.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from ..core.outputs import check_output
from ..models.modelfile import BASELINES
from ..report.drawing import PlotRequest, draw, parse_ranges, unused_flags
from ..report.size import DEFAULT_DPI, FigureSize
from ._app import app, float_option, friendly, names_given, print_json, stdout, warn


class KindChoice(StrEnum):
    model = "model"
    reliability = "reliability"
    curve = "curve"
    world = "world"
    map = "map"


_DESCRIPTIONS = {
    "model": "the learned P(cell occupied | s) (figure 4)",
    "reliability": "reliability diagram and Brier score per range bin",
    "curve": "the training curve",
    "world": "the world, true paths and collisions of a simulated log",
    "map": "the fused map beside the ground truth",
}


@app.command("plot")
@friendly
def plot_command(
    model: Annotated[
        Path | None,
        typer.Argument(
            readable=False,
            metavar="MODEL.npz",
            help="Model file (for the model, reliability and curve figures).",
        ),
    ] = None,
    *,
    output: Annotated[
        Path,
        typer.Option("--output", "-o", readable=False, help="Figure to write: .png, .svg or .pdf."),
    ],
    kind: Annotated[
        KindChoice | None,
        typer.Option(
            help="Which figure [default: map with --grids, world with --log, reliability with "
            "--samples, else model]."
        ),
    ] = None,
    ranges: Annotated[
        str | None,
        typer.Option(
            help="Readings of the model figure's panels, metres, comma-separated "
            "[default: 0.5,1.0,1.5,2.0,2.5 within the model's limits]."
        ),
    ] = None,
    compare: Annotated[
        list[str] | None,
        typer.Option(
            help="Baselines drawn in rows beneath the network: gaussian, histogram, base_rate, "
            "prior (repeat or comma-separate)."
        ),
    ] = None,
    hide_no_echo: Annotated[
        bool, typer.Option("--hide-no-echo", help="Leave out the no-echo (+inf) panel.")
    ] = False,
    samples: Annotated[
        Path | None,
        typer.Option(
            readable=False, help="Samples file to score the model on (the reliability figure)."
        ),
    ] = None,
    log: Annotated[
        Path | None,
        typer.Option(
            readable=False,
            help="Simulated log: its world, paths and collisions (the world figure).",
        ),
    ] = None,
    grids: Annotated[
        Path | None,
        typer.Option(readable=False, help="Grids file written by convert (the map figure)."),
    ] = None,
    world: Annotated[int, typer.Option(min=0, help="Which world of the log, counting from 0.")] = 0,
    robot_radius: Annotated[
        float, float_option(lo=0.0, help="Radius of the robot outline drawn, m (0: none).")
    ] = 0.25,
    dpi: Annotated[int, typer.Option(min=10, max=1200, help="Dots per inch.")] = DEFAULT_DPI,
    width: Annotated[
        float | None, float_option(help="Figure width, inches [default: per figure].")
    ] = None,
    height: Annotated[
        float | None, float_option(help="Figure height, inches [default: per figure].")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the summary as one JSON object.")
    ] = False,
) -> None:
    """Draw a figure: the learned model (the paper's figure 4), its calibration, its training
    curve, a simulated world, or a fused map."""
    read = [p for p in (model, samples, log, grids) if p is not None]
    check_output(output, force=force, inputs=read)
    request = PlotRequest(
        kind=None if kind is None else kind.value,
        model=model,
        ranges=None if ranges is None else parse_ranges(ranges),
        compare=names_given(compare, "--compare", BASELINES),
        no_echo=not hide_no_echo,
        samples=samples,
        log=log,
        grids=grids,
        world=world,
        robot_radius=robot_radius,
        size=FigureSize(width, height, dpi),
    )
    summary = draw(request, output, force=force)
    ignored = unused_flags(request)
    said = [f"the {summary.kind} figure does not use {', '.join(ignored)}: ignored"]
    warn((said if ignored else []) + summary.warnings)
    if json_output:
        print_json(summary.to_json())
        return
    stdout.print(
        f"wrote {output} ({summary.width_px}×{summary.height_px} px): "
        f"{_DESCRIPTIONS[summary.kind]}",
        markup=False,
    )
