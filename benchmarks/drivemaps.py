"""A simulated drive fused into an odom map in memory and scored on its truth (benchmark core).

The same fusion as ``convert`` (:class:`~sonarcal.maps.fusion.OdomMap` on the lattice of the model's
resolution, evidence from :mod:`sonarcal.maps.evidence`: a learned model's log-odds against its base
rate over the drive's readings, ``convert``'s default; a classical model's plain log-odds) and
the one map score (:mod:`sonarcal.maps.mapscore`), without writing a log: the drive's readings,
odometry poses and truth are taken straight from the simulator's episodes, as ``convert`` would
read them back from the log (the reading's odometry pose is the odometry sample at its time).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sonarcal.core import se2
from sonarcal.core.grid import Grid
from sonarcal.maps.evidence import Evidence
from sonarcal.maps.fusion import OdomMap
from sonarcal.maps.mapscore import score_map
from sonarcal.maps.novelty import ReadingNovelty
from sonarcal.maps.truth import TruthMap
from sonarcal.models.modelfile import Predictor
from sonarcal.models.support import FusionPolicy
from sonarcal.sim.config import SimConfig
from sonarcal.sim.simulator import Episode
from sonarcal.sim.world import World, rasterise

FloatArray = NDArray[np.float64]
_PREDICT_CHUNK = 256


@dataclass(frozen=True)
class Drive:
    """A drive's readings and what scoring its map needs.

    Attributes:
        ranges: (n,) readings, metres (±inf no echo / too close).
        sensor_odom: (n, 3) the sonar's pose in odom at each reading.
        truth: the world's ground truth; map_from_odom: (3,) the odom frame in ``map``.
        cone_width: rad, the sonar's field of view.
    """

    ranges: FloatArray
    sensor_odom: FloatArray
    truth: TruthMap
    map_from_odom: FloatArray
    cone_width: float


def drive_from_episodes(episodes: Iterable[Episode], config: SimConfig, world: World) -> Drive:
    """The :class:`Drive` of a simulated run in one world."""
    eps = list(episodes)
    ranges = np.array([e.reading_range for e in eps])
    odom = np.array([e.pose_odom[0] for e in eps])
    true = np.array([e.pose_true[0] for e in eps])
    mount = np.asarray(config.sonar.mount, dtype=np.float64)
    data, origin = rasterise(world, config.world.map_resolution)
    truth = TruthMap(data, np.array([origin[0], origin[1], 0.0]), config.world.map_resolution)
    map_from_odom = se2.compose(true[0], se2.invert(odom[0]))
    sensor_odom = se2.compose(odom, mount)
    return Drive(ranges, sensor_odom, truth, map_from_odom, config.sonar.field_of_view)


def predict(predictor: Predictor, ranges: FloatArray) -> FloatArray:
    """``predictor.predict`` in chunks (bounded memory)."""
    parts = [
        predictor.predict(ranges[i : i + _PREDICT_CHUNK])
        for i in range(0, ranges.shape[0], _PREDICT_CHUNK)
    ]
    return np.concatenate(parts)


@dataclass(frozen=True)
class Fusing:
    """How a model's sensor grids become evidence.

    Attributes:
        base_rate: against the model's mean output over the drive's readings (``convert``'s
            default for learned models), else against 0.5 (models made with prior 0.5).
        policy: the learned models' :class:`~sonarcal.models.support.FusionPolicy` (mask,
            temper, no-echo rule); None: every cell at full weight (``convert --fusion plain``).
    """

    base_rate: bool = True
    policy: FusionPolicy | None = None


def evidence_of(predictor: Predictor, drive: Drive, grid: Grid, fusing: Fusing) -> FloatArray:
    """(n, c, c) log-odds evidence of the drive's readings as ``fusing`` says (with the policy's
    novelty weights on the sensor grid ``grid``, as ``convert`` weighs them)."""
    p = predict(predictor, drive.ranges)
    base = p.mean(axis=0) if fusing.base_rate and p.shape[0] else None  # BaseRate's mean
    lo = Evidence(predictor, base, fusing.policy).of_probabilities(p, drive.ranges)
    novelty = ReadingNovelty.of_policy(fusing.policy, grid, drive.cone_width)
    if novelty is not None:
        lo *= novelty.weights(drive.sensor_odom)[:, None, None]
    return lo


def fuse(drive: Drive, evidence: FloatArray, grid: Grid) -> OdomMap:
    """The drive's odom map from per-reading evidence (n, c, c)."""
    odom = OdomMap(grid.resolution)
    odom.fuse_many(evidence, grid, drive.sensor_odom)
    return odom


def score(drive: Drive, odom: OdomMap) -> dict[str, float | int]:
    """The map score of ``odom`` on the drive's truth."""
    return score_map(
        odom.probabilities(),
        odom.known,
        odom.origin,
        odom.resolution,
        truth=drive.truth,
        map_from_odom=drive.map_from_odom,
    )


def map_score(
    drive: Drive, predictor: Predictor, grid: Grid, fusing: Fusing
) -> dict[str, float | int]:
    """Fuse the drive with ``predictor`` and score the map."""
    return score(drive, fuse(drive, evidence_of(predictor, drive, grid, fusing), grid))
