"""``sonarcal extract``: (s, G_bin) samples from range logs (ROS 2 and ROS 1)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..core.grid import Grid
from ..core.inputs import files_named, require_distinct
from ..core.outputs import check_output
from ..core.samples import save_samples
from ..core.trainstats import save_stats
from ..labels.extract import (
    ExtractOptions,
    ExtractResult,
    StatsResult,
    extract_samples,
    extract_stats,
    samples_meta,
)
from ..labels.labelling import Footprint
from ..labels.workers import DaskRunner, LocalRunner, Runner, default_jobs
from ..logs.topics import CONTACT_TOPIC, ODOM_TOPIC, RANGE_TOPIC
from ._app import (
    OdomTopicOption,
    RangeTopicsOption,
    RingOption,
    app,
    dropped_rows,
    float_option,
    friendly,
    print_json,
    print_table,
    progress_bar,
    warn,
)


@app.command("extract")
@friendly
def extract_command(
    logs: Annotated[
        list[Path],
        typer.Argument(
            readable=False, help="MCAP files, rosbag2 folders or ROS 1 bags, appended in order."
        ),
    ],
    output: Annotated[
        Path, typer.Option("-o", "--output", readable=False, help="The samples file to write.")
    ],
    range_topic: RangeTopicsOption = None,
    ring: RingOption = None,
    odom_topic: OdomTopicOption = ODOM_TOPIC,
    contact_topic: Annotated[
        str, typer.Option("--contact-topic", help="Bumper topic (see docs/extract.md for types).")
    ] = CONTACT_TOPIC,
    cells: Annotated[
        int, typer.Option("--cells", min=2, max=1024, help="Grid cells per side.")
    ] = 16,
    resolution: Annotated[
        float, float_option("--resolution", lo=0.001, help="Cell size, metres.")
    ] = 0.25,
    free_footprint: Annotated[
        str,
        typer.Option(
            "--free-footprint", help="Free the cells the centre crosses or the body sweeps."
        ),
    ] = "center",
    robot_radius: Annotated[
        float,
        float_option(
            "--robot-radius", lo=0.0, help="Robot radius for contacts without a point, m."
        ),
    ] = 0.25,
    max_is_no_echo: Annotated[
        bool, typer.Option("--max-is-no-echo", help="Readings equal to max_range mean no echo.")
    ] = False,
    max_gap: Annotated[
        float,
        float_option("--max-gap", lo=0.001, help="Longest odometry gap inside a path, s."),
    ] = 1.0,
    strict: Annotated[
        bool, typer.Option("--strict", help="Refuse damaged logs and fail if any log fails.")
    ] = False,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs", min=1, help="Worker processes for the recordings (default: the cores)."
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            metavar="ADDRESS",
            help="Run on this Dask distributed scheduler (tcp://host:port; sonarcal[dask]).",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
    stats: Annotated[
        bool,
        typer.Option(
            "--stats", help="Write the training statistics (a stats file) instead of the samples."
        ),
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Extract sense-and-drive samples (a reading and its labelled grid) from logs."""
    if free_footprint not in ("center", "body"):
        raise typer.BadParameter("must be 'center' or 'body'", param_hint="--free-footprint")
    footprint: Footprint = "center" if free_footprint == "center" else "body"
    require_distinct(logs)
    check_output(output, force=force, inputs=[*logs, *files_named(ring)])
    runner = _runner(jobs, scheduler)
    options = ExtractOptions(
        range_topic=tuple(range_topic) if range_topic else RANGE_TOPIC,
        ring=ring,
        odom_topic=odom_topic,
        contact_topic=contact_topic,
        grid=Grid(cells, resolution),
        footprint=footprint,
        robot_radius=robot_radius,
        max_is_no_echo=max_is_no_echo,
        max_gap_s=max_gap,
        strict=strict,
    )
    with runner.started() as runner, progress_bar("extracting", enabled=not as_json) as progress:
        if stats:
            made = extract_stats(logs, options, progress=progress, runner=runner)
            save_stats(output, made.stats, meta=samples_meta(options, made), force=force)
            result: ExtractResult | StatsResult = made
        else:
            result = extract_samples(logs, options, progress=progress, runner=runner)
            meta = samples_meta(options, result)
            save_samples(output, result.samples, meta=meta, force=force)
    warn(result.warnings)
    summary = result.summary
    if as_json:
        print_json({"output": str(output), **summary.to_json()})
        return
    print_table(
        f"extracted {output}",
        [
            ("samples", summary.samples),
            ("transducers", summary.transducers),
            ("empty readings (no transducer reading)", summary.empty_readings),
            ("samples ending in a hit", summary.hits),
            ("free labels", summary.free_labels),
            ("hit labels", summary.hit_labels),
            ("no-echo readings (+inf)", summary.no_echo),
            ("too-close readings (-inf)", summary.too_close),
            *dropped_rows(summary.dropped),
            ("paths cut by odometry gaps", summary.paths_cut_by_gaps),
            ("chunks lost to damage", summary.damage.chunks_lost),
            ("recordings that failed", len(summary.failed)),
        ],
    )


def _runner(jobs: int | None, scheduler: str | None) -> Runner:
    if scheduler is not None and jobs is not None:
        raise typer.BadParameter("give --jobs or --scheduler, not both", param_hint="--jobs")
    if scheduler is not None:
        return DaskRunner(scheduler)
    return LocalRunner(default_jobs() if jobs is None else jobs)
