"""A simulated drive fused into an odom map in memory and scored on its truth (benchmark core).

The same fusion as ``convert`` (:class:`~sonarcal.maps.fusion.OdomMap` on the lattice of the model's
resolution, evidence from :mod:`sonarcal.maps.evidence`: a learned model's log-odds against its base
rate over the drive's readings, ``convert``'s default; a classical model's plain log-odds) and
the one map score (:mod:`sonarcal.maps.mapscore`), without writing a log: the drive's readings,
odometry poses and truth are taken straight from the simulator's episodes, as ``convert`` would
read them back from the log (the reading's odometry pose is the odometry sample at its time).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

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
IntArray = NDArray[np.int64]
_PREDICT_CHUNK = 256


@dataclass(frozen=True)
class Drive:
    """A drive's readings and what scoring its map needs.

    Attributes:
        ranges: (n,) readings, metres (±inf no echo / too close).
        sensor_odom: (n, 3) the sensor's pose in odom at each reading.
        truth: the world's ground truth; map_from_odom: (3,) the odom frame in ``map``.
        cone_width: rad, the sonar's field of view.
        transducer: (n,) which of a ring's transducers (row of its mounts) made each reading;
            None: the one sonar.
    """

    ranges: FloatArray
    sensor_odom: FloatArray
    truth: TruthMap
    map_from_odom: FloatArray
    cone_width: float
    transducer: IntArray | None = None


def drive_from_episodes(
    episodes: Iterable[Episode], config: SimConfig, world: World, ring: FloatArray | None = None
) -> Drive:
    """The :class:`Drive` of a simulated run in one world (``ring``: the (t, 3) mounts a ring
    drive fired, :func:`sonarcal.sim.mapping.run_mapping_drive`; its readings' odometry poses
    interpolated at their times, as ``convert`` does)."""
    eps = list(episodes)
    odom = np.concatenate([e.pose_odom for e in eps])
    true0 = eps[0].pose_true[0]
    data, origin = rasterise(world, config.world.map_resolution)
    truth = TruthMap(data, np.array([origin[0], origin[1], 0.0]), config.world.map_resolution)
    map_from_odom = se2.compose(true0, se2.invert(odom[0]))
    if ring is None:
        ranges = np.array([e.reading_range for e in eps])
        reading_odom = np.array([e.pose_odom[0] for e in eps])
        mounts, transducer = np.asarray(config.sonar.mount, dtype=np.float64), None
    else:
        ranges = np.concatenate([_fired(e.ring_ranges) for e in eps])
        times = np.concatenate([_fired(e.ring_times) for e in eps])
        transducer = np.concatenate([_fired(e.ring_fired) for e in eps]).astype(np.int64)
        motion = np.concatenate([e.motion_time for e in eps])
        reading_odom, mounts = se2.interpolate(motion, odom, times), ring[transducer]
    sensor_odom = se2.compose(reading_odom, mounts)
    return Drive(ranges, sensor_odom, truth, map_from_odom, config.sonar.field_of_view, transducer)


def _fired(values: NDArray[Any] | None) -> NDArray[Any]:
    if values is None:
        raise ValueError("a ring drive's episode without its ring readings")
    return values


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


def _evidence(predictor: Predictor, ranges: FloatArray, fusing: Fusing) -> FloatArray:
    """(n, c, c) log-odds evidence of readings ``ranges`` (n,) as ``fusing`` says (no novelty)."""
    p = predict(predictor, ranges)
    base = p.mean(axis=0) if fusing.base_rate and p.shape[0] else None  # BaseRate's mean
    return Evidence(predictor, base, fusing.policy).of_probabilities(p, ranges)


def _novel(lo: FloatArray, drive: Drive, grid: Grid, policy: FusionPolicy | None) -> FloatArray:
    """``lo`` weighted by the novelty ``policy`` asks for over the drive's sensor poses."""
    novelty = ReadingNovelty.of_policy(policy, grid, drive.cone_width)
    if novelty is not None:
        lo *= novelty.weights(drive.sensor_odom)[:, None, None]
    return lo


def evidence_of(predictor: Predictor, drive: Drive, grid: Grid, fusing: Fusing) -> FloatArray:
    """(n, c, c) log-odds evidence of the drive's readings as ``fusing`` says (with the policy's
    novelty weights on the sensor grid ``grid``, as ``convert`` weighs them)."""
    return _novel(_evidence(predictor, drive.ranges, fusing), drive, grid, fusing.policy)


def evidence_per_transducer(
    models: Sequence[tuple[Predictor, Fusing]], drive: Drive, grid: Grid
) -> FloatArray:
    """(n, c, c) evidence of a ring drive's readings, each by the model of its transducer
    (``models[i]`` serves row ``i``; its base rate over that transducer's readings), novelty as
    the first model's policy says (every model of one training stores the same window)."""
    if drive.transducer is None:
        raise ValueError("per-transducer models need a ring drive")
    lo = np.zeros((drive.ranges.shape[0], grid.cells, grid.cells))
    for row, (predictor, fusing) in enumerate(models):
        pick = drive.transducer == row
        if pick.any():
            lo[pick] = _evidence(predictor, drive.ranges[pick], fusing)
    return _novel(lo, drive, grid, models[0][1].policy)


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


def map_score_per_transducer(
    drive: Drive, models: Sequence[tuple[Predictor, Fusing]], grid: Grid
) -> dict[str, float | int]:
    """Fuse a ring drive with one model per transducer and score the map."""
    return score(drive, fuse(drive, evidence_per_transducer(models, drive, grid), grid))
