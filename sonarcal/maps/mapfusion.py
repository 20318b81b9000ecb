"""Readings into maps, one after another: the sequential core of ``sonarcal convert``.

Pure numpy, no I/O. :class:`MapFusion` keeps the robot-centred
:class:`~sonarcal.maps.localmap.LocalMap` (moved with the odometry to each reading) and the
:class:`~sonarcal.maps.fusion.OdomMap`, and adds each reading's evidence to both (and to the
compared models' odom maps) over one set of :class:`~sonarcal.maps.fusion.Footprints`. With an
:class:`Adaptation` the network converts each reading as adapted so far and, once the reading is
fused, takes one delta-rule step towards the local map as it was *before* that reading (paper
§4.4, run-time adaptation; the guards are in :class:`AdaptSettings`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from ..core.grid import Grid
from ..errors import InputError
from ..models.network import RBFNetwork
from .evidence import Evidence
from .fusion import FUSE_BLOCK, Footprints, OdomMap, probability
from .keyframemap import KeyframeMap
from .localmap import LocalMap

FloatArray = NDArray[np.float64]
HISTORY_BLOCK = 500  # readings per entry of the adaptation history


def _relative(previous: FloatArray, current: FloatArray) -> FloatArray:
    """``previous⁻¹ ∘ current`` of two single poses (3,)."""
    c, s = math.cos(previous[2]), math.sin(previous[2])
    dx, dy = current[0] - previous[0], current[1] - previous[1]
    yaw = (current[2] - previous[2] + math.pi) % (2.0 * math.pi) - math.pi
    return np.array([c * dx + s * dy, -s * dx + c * dy, yaw])


@dataclass(frozen=True)
class AdaptSettings:
    """Run-time adaptation: how fast, and which cells of the local map count as targets.

    Attributes:
        learning_rate: γ of the delta rule (training's default is 0.002).
        min_confidence: a cell is a target only where the map's P(occupied) is at least this or
            at most ``1 − min_confidence``.
        min_observations: … and only where at least this many earlier readings covered it.
        min_disagreement: … and only where target and prediction differ by at least this.
        min_travel, min_turn: a reading is a *keyframe* when the robot has moved at least this
            far (m) or turned this much (rad) since the previous keyframe; only keyframes are
            learned from, and only they build the map the targets come from.
    """

    learning_rate: float = 0.0001
    min_confidence: float = 0.8
    min_observations: int = 3
    min_disagreement: float = 0.25
    min_travel: float = 0.5
    min_turn: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise InputError(f"the adaptation learning rate must be > 0, got {self.learning_rate}")
        if not 0.5 < self.min_confidence < 1.0:
            raise InputError(
                f"the adaptation confidence must be in (0.5, 1), got {self.min_confidence}"
            )
        if not 0.0 <= self.min_disagreement < 1.0:
            raise InputError(
                f"the adaptation disagreement must be in [0, 1), got {self.min_disagreement}"
            )
        if not (self.min_travel >= 0.0 and self.min_turn >= 0.0):
            raise InputError("the adaptation's keyframe distance and turn must be >= 0")
        if self.min_observations < 1:
            raise InputError(
                f"the adaptation needs >= 1 earlier observation, got {self.min_observations}"
            )

    def to_json(self) -> dict[str, Any]:
        return {
            "learning_rate": self.learning_rate,
            "min_confidence": self.min_confidence,
            "min_observations": self.min_observations,
            "min_disagreement": self.min_disagreement,
            "min_travel": self.min_travel,
            "min_turn": self.min_turn,
        }


def sight_lines(grid: Grid) -> NDArray[np.intp]:
    """(C, 4·cells) for each cell of the grid (flat), the cells its straight line from the sensor
    (the grid's centre) crosses before it, sampled at 4 points per cell; C pads the rows."""
    centres = grid.cell_centres().reshape(-1, 2)
    steps = 4 * grid.cells
    t = (np.arange(steps) + 0.5) / steps
    row, col, _ = grid.cell_index(t[None, :, None] * centres[:, None, :])
    flat = row * grid.cells + col
    own = np.arange(centres.shape[0])[:, None]
    return np.where(flat == own, centres.shape[0], flat).astype(np.intp)


@dataclass(frozen=True)
class AdaptationBlock:
    """One block of up to ``HISTORY_BLOCK`` readings of the adaptation: readings, target cells
    and their mean squared error before each step."""

    readings: int
    cells: int
    mse_before_step: float


@dataclass(frozen=True)
class AdaptationSummary:
    """What run-time adaptation (``convert --adapt``) did: its settings, the readings and
    keyframes it saw, the steps it took on how many target cells, and its history by block."""

    settings: AdaptSettings
    readings: int
    keyframes: int
    steps: int
    target_cells: int
    history_block: int
    history: tuple[AdaptationBlock, ...]

    def to_json(self) -> dict[str, Any]:
        """The record ``convert --json`` prints and the adapted model's meta keeps."""
        counts = asdict(self)
        del counts["settings"]
        return {**self.settings.to_json(), **counts}


class Adaptation:
    """A network adapted in place while it converts (give it a copy of the trained one).

    ``evidence`` (for its own keyframe map, every cell at full weight) and ``map_evidence`` (what
    the maps get: the same with the model's fusion policy) must wrap ``network`` (their base
    rate stays the one they were made with). Guards against a reading confirming itself or its
    near-copies:

    - targets come from a local map of its own, fused from *keyframes* only (readings at least
      ``min_travel`` / ``min_turn`` apart), sampled before the keyframe itself is added;
    - a cell is a target only where that map is confident, was seen by ``min_observations``
      earlier keyframes, disagrees with the network by ``min_disagreement``, and is *in sight*:
      every cell on the straight line from the sensor to it is confidently free, as the cells a
      sense-and-drive path can label are (behind an obstacle the map knows things the network
      was never taught, and training on them shifts what its outputs mean).
    """

    def __init__(
        self,
        network: RBFNetwork,
        evidence: Evidence,
        settings: AdaptSettings,
        *,
        sensor_grid: Grid,
        local_cells: int,
        map_evidence: Evidence | None = None,
    ) -> None:
        self.network = network
        self.evidence = evidence
        self.map_evidence = evidence if map_evidence is None else map_evidence
        self.settings = settings
        self.sensor_grid = sensor_grid
        self.lines = sight_lines(sensor_grid)
        self.local = KeyframeMap(Grid(local_cells, sensor_grid.resolution), count_observations=True)
        self.readings = 0
        self.keyframes = 0
        self.steps = 0
        self.cells = 0
        self.history: list[AdaptationBlock] = []
        self._block = [0.0, 0.0, 0.0]  # readings, target cells, their squared error
        self._pose: FloatArray | None = None
        self._centres: dict[tuple[float, ...], FloatArray] = {}

    def convert(self, range_m: float) -> FloatArray:
        """The current network's sensor grid (c, c) for one reading."""
        grid: FloatArray = self.network.predict(np.array([range_m]))[0]
        return grid

    def observe(
        self,
        pose: FloatArray,
        mount: FloatArray,
        range_m: float,
        prediction: FloatArray,
        evidence: FloatArray,
    ) -> None:
        """A converted reading: at a keyframe, learn from the keyframe map, then add to it."""
        self.readings += 1
        self._block[0] += 1
        if self._pose is not None:
            delta = _relative(self._pose, pose)
            s = self.settings
            if math.hypot(delta[0], delta[1]) < s.min_travel and abs(delta[2]) < s.min_turn:
                return
            self.local.move(delta)
        self._pose = pose
        self.keyframes += 1
        key = tuple(float(v) for v in mount)
        if key not in self._centres:
            self._centres[key] = se2.transform_points(mount, self.sensor_grid.cell_centres())
        self.learn(range_m, prediction, self.local.sample(self._centres[key]))
        self.local.fuse(evidence, self.sensor_grid, mount)
        if self._block[0] >= HISTORY_BLOCK:
            self.flush_history()

    def learn(self, range_m: float, prediction: FloatArray, view: FloatArray) -> None:
        """One delta-rule step towards ``view`` (layers, c, c), the map before this reading."""
        lo, known = view[0], view[1]
        observations = view[2]
        limit = math.log(self.settings.min_confidence / (1.0 - self.settings.min_confidence))
        confident = (known > 0.5) & (np.abs(lo) >= limit)
        free = np.append((confident & (lo < 0)).reshape(-1), True)
        mask = confident & (observations >= self.settings.min_observations - 1e-9)
        mask &= free[self.lines].all(axis=1).reshape(mask.shape)
        block = self._block
        if mask.any():
            base = self.evidence.base_logodds
            target = probability(lo if base is None else lo + base)
            mask &= np.abs(target - prediction) >= self.settings.min_disagreement
        if mask.any():
            block[1] += int(np.count_nonzero(mask))
            block[2] += float(((target - prediction)[mask] ** 2).sum())
            self.network.partial_fit(
                np.array([range_m]),
                target[None],
                mask[None],
                learning_rate=self.settings.learning_rate,
            )
            self.steps += 1
            self.cells += int(np.count_nonzero(mask))

    def flush_history(self) -> None:
        """Close the current history block (readings, target cells, their mean squared error)."""
        readings, cells, sse = self._block
        if readings:
            self.history.append(
                AdaptationBlock(int(readings), int(cells), sse / cells if cells else float("nan"))
            )
        self._block = [0.0, 0.0, 0.0]

    def summary(self) -> AdaptationSummary:
        """What the adaptation did so far (its history's open block closed)."""
        self.flush_history()
        return AdaptationSummary(
            self.settings,
            self.readings,
            self.keyframes,
            self.steps,
            self.cells,
            HISTORY_BLOCK,
            tuple(self.history),
        )


@dataclass
class FusedBatch:
    """What a batch of k readings produced for the output.

    Attributes:
        sensor_values: (k, c, c) int8 each reading's sensor grid, percent.
        local_values: (k, L, L) int8 the local map after each reading, percent or -1.
        maps: ``(i, values (h, w) int8, origin (2,) m)``: the odom map after reading ``i``.
    """

    sensor_values: NDArray[np.int8]
    local_values: NDArray[np.int8]
    maps: list[tuple[int, NDArray[np.int8], FloatArray]]


class MapFusion:
    """The local and odom maps of one run, fed reading by reading in time order.

    Args:
        sensor_grid: the model's grid.
        local_cells: cells per side of the local map (same resolution).
        max_odom_cells: the odom map's bound per side.
        map_period_ns: publish the odom map after the first reading at least this long after
            the previous publication.
    """

    def __init__(
        self,
        sensor_grid: Grid,
        local_cells: int,
        *,
        max_odom_cells: int = 4096,
        map_period_ns: int = 10**9,
    ) -> None:
        self.sensor_grid = sensor_grid
        self.local = LocalMap(Grid(local_cells, sensor_grid.resolution))
        self.odom = OdomMap(sensor_grid.resolution, max_cells=max_odom_cells)
        self.map_period_ns = map_period_ns
        self.next_map_ns: int | None = None
        self.readings = 0

    def fuse(
        self,
        time_ns: NDArray[np.int64],
        ranges: FloatArray,
        poses: FloatArray,
        mounts: FloatArray,
        *,
        probabilities: FloatArray | None = None,
        evidence: FloatArray | None = None,
        adaptation: Adaptation | None = None,
        compare: list[tuple[OdomMap, FloatArray]] | None = None,
        weights: FloatArray | None = None,
    ) -> FusedBatch:
        """Fuse k readings in order.

        Args:
            time_ns: (k,) log times; ranges: (k,) metres.
            poses: (k, 3) body poses in odom; mounts: (k, 3) each reading's sensor in the body.
            probabilities, evidence: (k, c, c) the network's sensor grids and their evidence
                (without adaptation).
            adaptation: converts and adapts reading by reading instead.
            compare: further odom maps, each with its model's evidence (k, c, c).
            weights: (k,) factors on the network's evidence in the maps (novelty weights;
                :mod:`sonarcal.maps.novelty`); the adaptation's own keyframe map is unweighted.
        """
        k = time_ns.shape[0]
        c = self.sensor_grid.cells
        if adaptation is None and (probabilities is None or evidence is None):
            raise InputError("MapFusion.fuse needs the readings' grids or an adaptation")
        sensor = np.zeros((k, c, c)) if probabilities is None else probabilities
        readings = np.zeros((k, c, c)) if evidence is None else evidence
        publish = self._publications(time_ns)
        sensor_poses = se2.compose(poses, mounts)
        res = self.sensor_grid.resolution
        if adaptation is not None:  # each reading converted by the network as adapted so far
            for i in range(k):
                sensor[i] = adaptation.convert(float(ranges[i]))
                one, reading = sensor[i][None], ranges[i : i + 1]
                own = adaptation.evidence.of_probabilities(one, reading)[0]
                adaptation.observe(poses[i], mounts[i], float(ranges[i]), sensor[i], own)
                readings[i] = adaptation.map_evidence.of_probabilities(one, reading)[0]
        if weights is not None:
            readings = readings * weights[:, None, None]
        local_values, snapshots = [], []
        for start in range(0, k, FUSE_BLOCK):
            part = slice(start, start + FUSE_BLOCK)
            footprints = Footprints.of(sensor_poses[part], self.sensor_grid, res)
            local_values.append(self.local.fuse(readings[part], footprints, poses[part]))
            wanted = [i - start for i in publish if start <= i < start + FUSE_BLOCK]
            snapshots += self.odom.fuse_footprints(readings[part], footprints, snapshots=wanted)
            for other, other_evidence in compare or ():
                other.fuse_footprints(other_evidence[part], footprints)
        maps = [(i, *snapshot) for i, snapshot in zip(publish, snapshots, strict=True)]
        self.readings += k
        sensor_values = np.rint(np.clip(sensor, 0.0, 1.0) * 100.0).astype(np.int8)
        local = (
            np.concatenate(local_values)
            if local_values
            else np.zeros((0, *self.local.values().shape), np.int8)
        )
        return FusedBatch(sensor_values, local, maps)

    def _publications(self, time_ns: NDArray[np.int64]) -> list[int]:
        """The readings after which the odom map is published (one per ``map_period_ns``)."""
        publish = []
        for i, t in enumerate(time_ns.tolist()):
            if self.next_map_ns is None or t >= self.next_map_ns:
                publish.append(i)
                self.next_map_ns = t + self.map_period_ns
        return publish

    def map_values(self) -> tuple[NDArray[np.int8], FloatArray]:
        """The odom map now: values (h, w) int8 and origin (2,) m."""
        return self.odom.values.copy(), self.odom.origin.copy()
