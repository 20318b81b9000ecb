"""``sonarcal demo``: the whole workflow on a simulated robot, into one folder, in about a minute.

1. simulate a calibration log: sense-and-drive in random worlds (the simulator's defaults, a new
   world every 100 episodes, seed 0), so that the model's expectation runs over environments,
   except that half the first segments go straight along the sonar's boresight
   (``drive.straight_first = 0.5``: more labels in the beam; docs/maps.md measures the maps);
2. simulate two drives in the embedded world ``sonarcal/data/demo_world.toml``, which the
   calibration never saw, with exact odometry, so that the fused map shows the sensor model rather
   than metres of drift (docs/convert.md measures both): a sense-and-drive test drive, driving on
   after each collision (``test_drive.toml``), whose labels score the models, and a mapping drive
   (``simulate --mapping``) as a robot maps a room;
3. extract samples from the calibration and the test drive, train the network (and the
   baselines, and the fitted cone) on the calibration samples, evaluate everything on the test
   drive's samples;
4. convert the mapping drive into fused occupancy grids with the network and, for comparison,
   every other sensor model (:data:`MAP_MODELS`), scored on the ground truth; draw the paper's
   figure 4, the calibration on the test drive and the fused map.

Odometry is logged at :data:`ODOM_RATE_HZ` (2 Hz) rather than 10 Hz: the simulator logs a sample at
every turn, stop and contact anyway, so the labels are the same and the logs five times smaller.
:func:`bundle_profile` measures the paper's qualitative result on the trained model.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .core.outputs import atomic_output
from .core.progress import ProgressFn, no_progress
from .core.samples import Samples, file_sha256, save_samples
from .errors import OutputError
from .labels.extract import ExtractOptions, extract_samples, samples_meta
from .logs.simlog import write_simulation_log
from .maps.convert import ConvertOptions, convert_logs
from .maps.mapscore import MapScores
from .models.evaluation import Evaluation, ModelScores, evaluate_model, scores_from_json
from .models.modelfile import TrainedModel, save_model
from .models.training import train_model
from .report.drawing import PlotRequest, draw
from .sim.config import EXACT_ODOMETRY, SimConfig, default_config, with_overrides
from .sim.files import load_config

ODOM_RATE_HZ = 2.0
CALIBRATION_SEED = 0
TEST_SEED = 1
STRAIGHT_FIRST = 0.5
MAP_MODELS = ("gaussian", "cone", "range-sensor-layer", "tuned-cone")
"""What the mapping drive is also fused with: the fitted baseline and the classical models."""
FILES = {
    "calibration.mcap": "calibration log: sense-and-drive in random worlds",
    "calibration.npz": "samples extracted from the calibration log",
    "model.npz": "the trained network, its baselines and the cone fitted to the same samples",
    "test_drive.mcap": "test drive in the demo world (continuous, exact odometry, another seed)",
    "test_drive.npz": "samples extracted from the test drive",
    "mapping_drive.mcap": "a mapping drive in the demo world (continuous, 10 Hz, exact odometry)",
    "evaluation.json": "scores of every model on the test drive's samples",
    "grids.mcap": "the mapping drive converted: sensor grids, local and fused maps",
    "fig4.png": "the learned model as the paper's figure 4, the Gaussian beneath",
    "reliability.png": "calibration and Brier per range bin on the test drive",
    "map.png": "the fused map of the mapping drive beside the ground truth",
}


@dataclass(frozen=True)
class DemoOptions:
    """How big a demo to run (the defaults take about a minute on two cores)."""

    calibration_episodes: int = 8000
    test_episodes: int = 1000
    mapping_seconds: float = 120.0
    hidden: int = 20


@dataclass(frozen=True)
class DemoResult:
    """What the demo made: files (name → description), scores, the bundle, stage times (s), the
    conversion's summary and the held-out calibration scores (``train``'s test part)."""

    outdir: Path
    files: dict[str, str]
    evaluation: Evaluation
    bundle: list[BundleRow]
    seconds: dict[str, float]
    warnings: list[str] = field(default_factory=list)
    convert: dict[str, Any] = field(default_factory=dict)
    held_out: dict[str, ModelScores] = field(default_factory=dict)

    @property
    def maps(self) -> dict[str, MapScores] | None:
        """The mapping drive's map per model scored on the ground truth (None: not scored)."""
        truth = self.convert.get("ground_truth")
        if truth is None:
            return None
        return {name: MapScores.from_json(s) for name, s in truth["models"].items()}


@dataclass(frozen=True)
class BundleRow:
    """:func:`bundle_profile` at one reading ``range_m`` (m): the bundle's ``width_m`` (m), the
    mean p in the cone and to the side, the largest p ahead (None where no cell is)."""

    range_m: float
    width_m: float
    cone_p: float | None
    side_p: float | None
    ahead_p: float | None

    def to_json(self) -> dict[str, float | None]:
        """``{"range_m", "width_m", "cone_p", "side_p", "ahead_p"}``."""
        return asdict(self)


def data_file(name: str) -> Path:
    """A file shipped in ``sonarcal/data``."""
    return Path(str(resources.files("sonarcal") / "data" / name))


def calibration_config() -> SimConfig:
    """The calibration run: the simulator's defaults (random worlds) with half the first segments
    along the boresight (:data:`STRAIGHT_FIRST`), odometry at 2 Hz."""
    return with_overrides(
        default_config(),
        **{"drive.odom_rate_hz": ODOM_RATE_HZ, "drive.straight_first": STRAIGHT_FIRST},
    )


def test_drive_config() -> SimConfig:
    """The test drive: ``test_drive.toml`` in the demo world, exact odometry at 2 Hz."""
    return with_overrides(
        load_config(data_file("test_drive.toml")),
        **{"drive.odom_rate_hz": ODOM_RATE_HZ, "world.file": str(data_file("demo_world.toml"))},
        **EXACT_ODOMETRY,
    )


def mapping_drive_config(seconds: float) -> SimConfig:
    """The mapping drive: ``seconds`` of wandering in the demo world, exact odometry."""
    return with_overrides(
        default_config(),
        **{"mapping.duration": seconds, "world.file": str(data_file("demo_world.toml"))},
        **EXACT_ODOMETRY,
    )


def check_outdir(outdir: Path, *, force: bool) -> None:
    """Refuse a folder that holds an earlier demo's outputs (without force), or a file."""
    if outdir.exists() and not outdir.is_dir():
        raise OutputError(f"{outdir} is a file; give a folder for the demo's outputs")
    if outdir.is_dir() and not os.access(outdir, os.R_OK | os.W_OK | os.X_OK):
        raise OutputError(f"folder {outdir} cannot be read and written: permission denied")
    if outdir.is_dir() and not force:
        found = sorted(name for name in FILES if (outdir / name).exists())
        if found:
            raise OutputError(
                f"{outdir} holds an earlier demo's outputs ({', '.join(found)}); "
                "pass --force to overwrite them or give another folder"
            )


class _Stages:
    """One progress display over all stages: each gets a share of the bar by its weight."""

    def __init__(self, weights: dict[str, float], progress: ProgressFn) -> None:
        self.total = sum(weights.values())
        self.weights = weights
        self.done = 0.0
        self.progress = progress
        self.seconds: dict[str, float] = {}

    def run(self, name: str, status: str, work: Callable[[ProgressFn], Any]) -> Any:
        weight = self.weights[name]
        start = self.done

        def sub(completed: float, total: float, detail: str = "") -> None:
            self.progress(start + weight * completed, self.total, status)

        sub(0.0, 1.0)
        begin = time.perf_counter()
        result = work(_part(sub, 0.0, 1.0))
        self.seconds[name] = round(time.perf_counter() - begin, 3)
        self.done = start + weight
        self.progress(self.done, self.total, status)
        return result


def _part(progress: ProgressFn, low: float, high: float) -> ProgressFn:
    """A :data:`ProgressFn` for the share ``[low, high]`` of ``progress``'s bar."""

    def update(completed: float, total: float, status: str = "") -> None:
        share = min(completed / total, 1.0) if total else 0.0
        progress(low + (high - low) * share, 1.0, status)

    return update


def _weights(options: DemoOptions) -> dict[str, float]:
    """Expected seconds of each stage (measured on the 2-core development machine)."""
    cal, test = options.calibration_episodes, options.test_episodes
    readings = 10.0 * options.mapping_seconds
    return {
        "simulate calibration": 1.2e-3 * cal,
        "simulate test drives": 1.9e-3 * test + 1.0e-3 * readings,
        "extract": 1.9e-3 * (cal + test),
        "train": 1.5,
        "evaluate": 0.5,
        "convert": 4.0e-3 * readings,
        "plot": 4.0,
    }


def _write_json(path: Path, data: dict[str, Any], *, force: bool) -> None:
    def safe(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: safe(v) for k, v in value.items()}
        if isinstance(value, list):
            return [safe(v) for v in value]
        return value

    with atomic_output(path, force=force) as tmp:
        tmp.write_text(json.dumps(safe(data), indent=1) + "\n", encoding="utf-8")


class _Workflow:
    """The demo's stages over its files: each method one stage, given its share of the progress."""

    def __init__(self, outdir: Path, options: DemoOptions, *, force: bool) -> None:
        self.path = {name: outdir / name for name in FILES}
        self.options = options
        self.force = force
        self.warnings: list[str] = []

    def simulate_calibration(self, p: ProgressFn) -> None:
        write_simulation_log(
            self.path["calibration.mcap"],
            calibration_config(),
            episodes=self.options.calibration_episodes,
            seed=CALIBRATION_SEED,
            force=self.force,
            progress=p,
        )

    def simulate_test_drives(self, p: ProgressFn) -> None:
        write_simulation_log(
            self.path["test_drive.mcap"],
            test_drive_config(),
            episodes=self.options.test_episodes,
            seed=TEST_SEED,
            force=self.force,
            progress=_part(p, 0.0, 0.5),
        )
        write_simulation_log(
            self.path["mapping_drive.mcap"],
            mapping_drive_config(self.options.mapping_seconds),
            episodes=0,
            seed=TEST_SEED,
            force=self.force,
            progress=_part(p, 0.5, 1.0),
        )

    def extract(self, p: ProgressFn) -> tuple[Samples, Samples]:
        options = self.options
        share = options.calibration_episodes / (
            options.calibration_episodes + options.test_episodes
        )
        path = self.path
        out = []
        for log, npz, lo, hi in (
            ("calibration.mcap", "calibration.npz", 0.0, share),
            ("test_drive.mcap", "test_drive.npz", share, 1.0),
        ):
            ext = ExtractOptions()
            result = extract_samples([path[log]], ext, progress=_part(p, lo, hi))
            save_samples(
                path[npz],
                result.samples,
                meta=samples_meta(ext, result),
                force=self.force,
            )
            self.warnings.extend(result.warnings)
            out.append(result.samples)
        return out[0], out[1]

    def train(self, calibration: Samples, p: ProgressFn) -> TrainedModel:
        model = train_model(
            calibration,
            hidden=self.options.hidden,
            seed=CALIBRATION_SEED,
            samples_sha256=file_sha256(self.path["calibration.npz"]),
            progress=p,
        )
        save_model(self.path["model.npz"], model, force=self.force)
        return model

    def evaluate(self, model: TrainedModel, test: Samples) -> Evaluation:
        report = evaluate_model(model, test)
        _write_json(self.path["evaluation.json"], report.to_json(), force=self.force)
        return report

    def convert(self, model: TrainedModel, p: ProgressFn) -> dict[str, Any]:
        result = convert_logs(
            [self.path["mapping_drive.mcap"]],
            model,
            self.path["grids.mcap"],
            ConvertOptions(compare=MAP_MODELS),
            force=self.force,
            progress=p,
        )
        self.warnings.extend(result.warnings)
        return result.summary.to_json()

    def plot(self, p: ProgressFn) -> None:
        path = self.path
        requests = {
            "fig4.png": PlotRequest(model=path["model.npz"], compare=("gaussian",)),
            "reliability.png": PlotRequest(model=path["model.npz"], samples=path["test_drive.npz"]),
            "map.png": PlotRequest(grids=path["grids.mcap"]),
        }
        for k, (name, request) in enumerate(requests.items()):
            draw(request, path[name], force=self.force)
            p(k + 1, len(requests), name)


def run_demo(
    outdir: Path,
    options: DemoOptions = DemoOptions(),
    *,
    force: bool = False,
    progress: ProgressFn = no_progress,
) -> DemoResult:
    """Run the whole workflow into ``outdir`` (created if missing).

    Raises:
        OutputError: ``outdir`` holds an earlier demo's outputs (without ``force``) or cannot be
            written.
    """
    outdir = Path(outdir)
    check_outdir(outdir, force=force)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot make the folder {outdir}: {err.strerror or err}") from err
    run = _Workflow(outdir, options, force=force)
    stages = _Stages(_weights(options), progress)
    stages.run("simulate calibration", "simulating the calibration log", run.simulate_calibration)
    stages.run("simulate test drives", "simulating the test drives", run.simulate_test_drives)
    calibration, test = stages.run("extract", "extracting samples", run.extract)
    model: TrainedModel = stages.run(
        "train", "training the network", lambda p: run.train(calibration, p)
    )
    evaluation: Evaluation = stages.run(
        "evaluate", "evaluating on the test drive", lambda p: run.evaluate(model, test)
    )
    converted: dict[str, Any] = stages.run(
        "convert", "converting the mapping drive", lambda p: run.convert(model, p)
    )
    stages.run("plot", "drawing the figures", run.plot)
    return DemoResult(
        outdir,
        dict(FILES),
        evaluation,
        bundle_profile(model),
        stages.seconds,
        run.warnings,
        converted,
        scores_from_json(model.meta["scores"].get("test")) or {},
    )


def bundle_profile(
    model: TrainedModel, ranges: Sequence[float] = (0.5, 1.0, 1.5)
) -> list[BundleRow]:
    """The paper's qualitative results (§4.5, figure 4), measured on the network's grids.

    For each reading ``s`` (metres), over the *arc*: the cells ahead of the sensor (x > 0) whose
    centre lies within 0.75 cells of distance ``s``, where the echo came from:

    * ``side_p``: the arc's background, the mean p of its cells beyond 60° of the boresight;
    * ``cone_p``: the mean p of its cells within 30° of the boresight;
    * ``width_m``: the RMS lateral offset |y| of the arc's cells, each weighted by how far its p
      stands above the background, ``max(p − side_p, 0)``: how wide the bundle is;
    * ``ahead_p``: the largest p of the cells within 20° of the boresight between one cell and
      ``s`` minus one cell from the sensor (None when there are none): the free space in front.
    """
    grid = model.grid
    centres = grid.cell_centres()
    x, y = centres[..., 0], centres[..., 1]
    distance = np.hypot(x, y)
    bearing = np.abs(np.arctan2(y, x))
    grids = model.predict(np.asarray(ranges, dtype=np.float64))
    out: list[BundleRow] = []
    for s, p in zip(ranges, grids, strict=True):
        arc = (np.abs(distance - s) <= 0.75 * grid.resolution) & (x > 0)
        cone = arc & (bearing <= math.radians(30))
        side = arc & (bearing >= math.radians(60))
        background = float(p[side].mean()) if side.any() else 0.0
        weight = np.clip(p - background, 0.0, None) * arc
        width = math.sqrt(float((weight * y**2).sum() / weight.sum())) if weight.sum() else 0.0
        ahead = (
            (bearing <= math.radians(20))
            & (distance > grid.resolution)
            & (distance < s - grid.resolution)
        )
        out.append(
            BundleRow(
                range_m=float(s),
                width_m=width,
                cone_p=float(p[cone].mean()) if cone.any() else None,
                side_p=background if side.any() else None,
                ahead_p=float(p[ahead].max()) if ahead.any() else None,
            )
        )
    return out
