"""``sonarcal simulate``: a physical sonar robot doing sense-and-drive into a ROS 2 MCAP log (or,
for a ring, a RosAria-style ROS 1 bag)."""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path
from typing import Annotated

import typer

from ..core.inputs import files_named
from ..core.outputs import check_output
from ..core.ring import Ring, load_ring
from ..errors import ConfigError
from ..logs.rosaria import write_rosaria_simulation
from ..logs.simlog import write_simulation_log
from ..sim.config import SonarConfig, default_config, with_overrides
from ..sim.files import load_config
from ._app import app, float_option, friendly, print_json, print_table, progress_bar, warn

FORMATS = {"mcap": (".mcap", "an MCAP log"), "ros1-pointcloud": (".bag", "a ROS 1 bag")}
"""--format -> the file name ending and what the file is."""


def _unused_ring_limits(ring: Ring, sonar: SonarConfig) -> list[str]:
    """A ring file's limits and cone that differ from the simulated sonar's (``[sonar]`` sets
    every transducer's), said rather than silently not used."""
    differ = [
        f"{name} {theirs:g}{unit} (the simulated sonar's {ours:g}{unit})"
        for name, theirs, ours, unit in (
            ("min_range", ring.min_range, sonar.min_range, " m"),
            ("max_range", ring.max_range, sonar.max_range, " m"),
            (
                "field of view",
                math.degrees(ring.field_of_view),
                math.degrees(sonar.field_of_view),
                "°",
            ),
        )
        if not math.isclose(theirs, ours, rel_tol=1e-6)
    ]
    if not differ:
        return []
    return [
        f"the ring file gives {', '.join(differ)}: the transducers simulate the config's "
        "[sonar] limits and cone, not the ring file's"
    ]


@app.command("simulate")
@friendly
def simulate_command(
    output: Annotated[
        Path, typer.Option("-o", "--output", readable=False, help="The MCAP log to write.")
    ],
    episodes: Annotated[
        int, typer.Option("--episodes", min=1, help="Sense-and-drive episodes (readings).")
    ] = 2000,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of every random choice.")] = 0,
    config: Annotated[
        Path | None,
        typer.Option("--config", readable=False, help="TOML file overriding simulator parameters."),
    ] = None,
    world: Annotated[
        Path | None,
        typer.Option("--world", readable=False, help="TOML world file used for every episode."),
    ] = None,
    odom_rate: Annotated[
        float | None, float_option("--odom-rate", help="Odometry rate while moving, Hz [10].")
    ] = None,
    segments: Annotated[
        int | None, typer.Option("--segments", help="Most straight segments per path [5].")
    ] = None,
    world_every: Annotated[
        int | None, typer.Option("--world-every", help="Episodes per random world [100].")
    ] = None,
    mapping: Annotated[
        float | None,
        float_option(
            "--mapping",
            lo=0.0,
            lo_open=True,
            help="A continuous mapping drive of this many seconds (at least one sonar period, "
            "1 / mapping.sonar_rate_hz) instead of sense-and-drive (mapping.duration; "
            "--episodes is ignored).",
        ),
    ] = None,
    ring: Annotated[
        str | None,
        typer.Option(
            "--ring",
            help="Mount a sonar ring instead of the one sonar: pioneer3dx, pioneer3dx-front or a "
            "ring FILE.toml; transducer i publishes Range on /sonar/<i> in frame sonar_<i> "
            "(docs/simulator.md#sonar-rings).",
        ),
    ] = None,
    log_format: Annotated[
        str,
        typer.Option(
            "--format",
            help="mcap (ROS 2, default) or ros1-pointcloud: with --ring, a RosAria-style ROS 1 "
            "bag (/RosAria/sonar PointCloud, /RosAria/pose, /tf, /bumper; "
            "docs/simulator.md#ros-1-bags).",
        ),
    ] = "mcap",
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Simulate a sonar robot doing sense-and-drive and write the ROS 2 MCAP log."""
    check_output(output, force=force, inputs=files_named(config, world, ring))
    cfg = load_config(config) if config is not None else default_config()
    flags = {  # config key -> (its flag, the flag's value)
        "drive.odom_rate_hz": ("--odom-rate", odom_rate),
        "drive.segments": ("--segments", segments),
        "world.world_every": ("--world-every", world_every),
        "world.file": ("--world", None if world is None else str(world)),
        "mapping.duration": ("--mapping", mapping),
    }
    for key, (flag, value) in flags.items():
        if value is None:
            continue
        try:
            cfg = with_overrides(cfg, **{key: value})
        except ConfigError as err:  # a flag's value out of range: a usage error naming the flag
            raise typer.BadParameter(str(err).removeprefix(key).strip(), param_hint=flag) from None
    check_output(output, force=force, inputs=files_named(cfg.world.file or None))  # --config's
    if log_format not in FORMATS:
        raise typer.BadParameter(
            f"{log_format!r} is not one of {', '.join(FORMATS)}", param_hint="--format"
        )
    if log_format == "ros1-pointcloud" and ring is None:
        raise typer.BadParameter(
            "ros1-pointcloud writes a sonar ring's bag: give --ring", param_hint="--format"
        )
    suffix, kind = FORMATS[log_format]
    if output.suffix in (".mcap", ".bag") and output.suffix != suffix:
        warn(
            [
                f"{output} gets {kind} (--format {log_format}) though its name ends in "
                f"{output.suffix}: readers go by the content, but consider "
                f"{output.with_suffix(suffix).name}"
            ]
        )
    geometry = load_ring(ring) if ring else None
    if geometry is not None and Path(ring or "").is_file():
        warn(_unused_ring_limits(geometry, cfg.sonar))
    off = math.hypot(*cfg.sonar.mount[:2])
    if geometry is None and off > cfg.robot.radius:
        warn(
            [
                f"sonar.mount puts the sonar {off:g} m from the robot's centre, outside its "
                f"{cfg.robot.radius:g} m radius: it reads from outside the robot (and inside "
                "walls the robot touches)"
            ]
        )
    write = (
        partial(write_rosaria_simulation, ring=geometry)
        if geometry is not None and log_format == "ros1-pointcloud"
        else partial(write_simulation_log, ring=geometry)
    )
    with progress_bar("simulating", enabled=not as_json) as progress:
        summary = write(output, cfg, episodes=episodes, seed=seed, force=force, progress=progress)
    if as_json:
        print_json(summary.to_json())
        return
    print_table(
        f"simulated {output}",
        [
            ("episodes", summary.episodes),
            ("collisions", summary.collisions),
            ("no-echo readings", summary.no_echo),
            ("too-close readings", summary.too_close),
            ("worlds", summary.worlds),
            ("messages", summary.messages),
            ("log duration [s]", summary.duration_s),
        ],
    )
