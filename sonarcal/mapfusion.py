"""Readings into maps, one after another: the sequential core of ``sonarcal convert``.

Pure numpy, no I/O. :class:`MapFusion` keeps the robot-centred :class:`~sonarcal.fusion.LocalMap`
aligned with the body (resampled with the odometry between readings) and the
:class:`~sonarcal.fusion.OdomMap`, and adds each reading's evidence to both. With an
:class:`Adaptation` the network converts each reading as adapted so far and, once the reading is
fused, takes one delta-rule step towards the local map as it was *before* that reading (paper
§4.4, run-time adaptation; the guards are in :class:`AdaptSettings`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import se2
from .errors import InputError
from .evidence import Evidence
from .fusion import LocalMap, OdomMap, occupancy_values, probability
from .grid import Grid
from .network import RBFNetwork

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
    """

    learning_rate: float = 0.0005
    min_confidence: float = 0.8
    min_observations: int = 3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise InputError(f"the adaptation learning rate must be > 0, got {self.learning_rate}")
        if not 0.5 < self.min_confidence < 1.0:
            raise InputError(
                f"the adaptation confidence must be in (0.5, 1), got {self.min_confidence}"
            )
        if self.min_observations < 1:
            raise InputError(
                f"the adaptation needs >= 1 earlier observation, got {self.min_observations}"
            )

    def to_json(self) -> dict[str, Any]:
        return {
            "learning_rate": self.learning_rate,
            "min_confidence": self.min_confidence,
            "min_observations": self.min_observations,
        }


@dataclass
class Adaptation:
    """A network adapted in place while it converts (give it a copy of the trained one).

    ``evidence`` must wrap ``network`` (its base rate stays the one it was made with).
    """

    network: RBFNetwork
    evidence: Evidence
    settings: AdaptSettings
    readings: int = 0
    steps: int = 0
    cells: int = 0
    history: list[dict[str, float]] = field(default_factory=list)
    _block: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # readings, cells, sse

    def convert(self, range_m: float) -> FloatArray:
        """The current network's sensor grid (c, c) for one reading."""
        grid: FloatArray = self.network.predict(np.array([range_m]))[0]
        return grid

    def learn(self, range_m: float, prediction: FloatArray, view: FloatArray) -> None:
        """One delta-rule step towards ``view`` (layers, c, c), the map before this reading."""
        self.readings += 1
        lo, known = view[0], view[1]
        observations = view[2]
        limit = math.log(self.settings.min_confidence / (1.0 - self.settings.min_confidence))
        mask = (known > 0.5) & (observations >= self.settings.min_observations - 1e-9)
        mask &= np.abs(lo) >= limit
        block = self._block
        block[0] += 1
        if mask.any():
            base = self.evidence.base_logodds
            target = probability(lo if base is None else lo + base)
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
        if block[0] >= HISTORY_BLOCK:
            self.flush_history()

    def flush_history(self) -> None:
        """Close the current history block (readings, target cells, their mean squared error)."""
        readings, cells, sse = self._block
        if readings:
            self.history.append(
                {
                    "readings": int(readings),
                    "cells": int(cells),
                    "mse_before_step": sse / cells if cells else float("nan"),
                }
            )
        self._block = [0.0, 0.0, 0.0]

    def to_json(self) -> dict[str, Any]:
        self.flush_history()
        return {
            **self.settings.to_json(),
            "readings": self.readings,
            "steps": self.steps,
            "target_cells": self.cells,
            "history_block": HISTORY_BLOCK,
            "history": self.history,
        }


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
        count_observations: count readings per local cell (adaptation needs it).
    """

    def __init__(
        self,
        sensor_grid: Grid,
        local_cells: int,
        *,
        max_odom_cells: int = 4096,
        map_period_ns: int = 10**9,
        count_observations: bool = False,
    ) -> None:
        self.sensor_grid = sensor_grid
        self.local = LocalMap(
            Grid(local_cells, sensor_grid.resolution), count_observations=count_observations
        )
        self.odom = OdomMap(sensor_grid.resolution, max_cells=max_odom_cells)
        self.map_period_ns = map_period_ns
        self.next_map_ns: int | None = None
        self.readings = 0
        self._pose: FloatArray | None = None
        self._centres: dict[tuple[float, ...], FloatArray] = {}

    def _sensor_centres(self, mount: FloatArray) -> FloatArray:
        key = tuple(float(v) for v in mount)
        if key not in self._centres:
            self._centres[key] = se2.transform_points(mount, self.sensor_grid.cell_centres())
        return self._centres[key]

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
    ) -> FusedBatch:
        """Fuse k readings in order.

        Args:
            time_ns: (k,) log times; ranges: (k,) metres.
            poses: (k, 3) body poses in odom; mounts: (k, 3) each reading's sensor in the body.
            probabilities, evidence: (k, c, c) the network's sensor grids and their evidence
                (without adaptation).
            adaptation: converts and adapts reading by reading instead.
            compare: further odom maps, each with its model's evidence (k, c, c).
        """
        k = time_ns.shape[0]
        c, n = self.sensor_grid.cells, self.local.grid.cells
        if adaptation is None and (probabilities is None or evidence is None):
            raise InputError("MapFusion.fuse needs the readings' grids or an adaptation")
        sensor = np.zeros((k, c, c)) if probabilities is None else probabilities
        readings = np.zeros((k, c, c)) if evidence is None else evidence
        local_lo = np.empty((k, n, n), dtype=np.float32)
        local_known = np.empty((k, n, n), dtype=bool)
        publish: list[int] = []  # readings after which the odom map is published
        local = self.local
        for i in range(k):
            pose, mount = poses[i], mounts[i]
            if self._pose is not None:
                local.move(_relative(self._pose, pose))
            self._pose = pose
            if adaptation is not None:
                view = local.sample(self._sensor_centres(mount))
                sensor[i] = adaptation.convert(float(ranges[i]))
                readings[i] = adaptation.evidence.of_probabilities(sensor[i])
            local.fuse(readings[i], self.sensor_grid, mount)
            if adaptation is not None:
                adaptation.learn(float(ranges[i]), sensor[i], view)
            local_lo[i] = local.logodds
            np.greater(local.known, 0.5, out=local_known[i])
            t = int(time_ns[i])
            if self.next_map_ns is None or t >= self.next_map_ns:
                publish.append(i)
                self.next_map_ns = t + self.map_period_ns
        sensor_poses = se2.compose(poses, mounts)
        snapshots = self.odom.fuse_many(readings, self.sensor_grid, sensor_poses, snapshots=publish)
        for other, other_evidence in compare or ():
            other.fuse_many(other_evidence, self.sensor_grid, sensor_poses)
        maps = [
            (i, occupancy_values(lo, known), origin)
            for i, (lo, known, origin) in zip(publish, snapshots, strict=True)
        ]
        self.readings += k
        sensor_values = np.rint(np.clip(sensor, 0.0, 1.0) * 100.0).astype(np.int8)
        return FusedBatch(sensor_values, occupancy_values(local_lo, local_known), maps)

    def map_values(self) -> tuple[NDArray[np.int8], FloatArray]:
        """The odom map now: values (h, w) int8 and origin (2,) m."""
        return occupancy_values(self.odom.logodds, self.odom.known), self.odom.origin.copy()
