"""The one map score (issue 11): a fused map against a simulated world's ground truth.

Pure numpy, no I/O. Used by ``convert``'s ground-truth report and by the map benchmark.

1. **Truth on the map's lattice.** The fused map's cells are the squares
   ``[col·res, (col + 1)·res) × [row·res, (row + 1)·res)`` of its lattice in ``odom``. The truth (a
   ``nav_msgs/OccupancyGrid`` in ``map``: 100 occupied, 0 free, -1 outside the room, usually 0.05 m)
   is sampled in each lattice cell on a square of points spaced at most half a truth cell apart,
   edges included (inset by 10⁻⁶ of a cell). A lattice cell is **occupied** when any point falls in
   an occupied truth cell (any part of an obstacle lies in it), **free** when every point falls in a
   free truth cell, and else of unknown truth (not scored). Every lattice cell that covers some part
   of the truth's grid is considered, observed or not.
2. **Scores** over the cells of known truth, ``p`` the map's probability, 0.5 where the map has no
   evidence (unobserved):

   - ``auc``: the probability that a random truth-occupied cell has a higher ``p`` than a random
     truth-free one, ties counting one half (the Mann–Whitney statistic with averaged ranks);
   - ``brier``: ``mean((p − y)²)``, y = 1 occupied, 0 free (0.25 for a map that knows nothing);
   - ``occupied_called_occupied``: among *observed* truth-occupied cells, the share with p > 0.5;
   - ``free_called_free``: among *observed* truth-free cells, the share with p < 0.5;
   - ``observed``: the share of cells of known truth that the map observed;

   and the counts ``cells``, ``occupied_cells``, ``free_cells``, ``observed_cells``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from .truth import TruthMap

FloatArray = NDArray[np.float64]
_CHUNK = 16384  # lattice cells labelled at a time
_INSET = 1e-6


def _ranks(values: FloatArray) -> FloatArray:
    """1-based ranks of ``values`` (n,), ties given their average rank."""
    order = np.argsort(values, kind="stable")
    sorted_values = values[order]
    starts = np.flatnonzero(np.concatenate([[True], sorted_values[1:] != sorted_values[:-1]]))
    ends = np.concatenate([starts[1:], [values.shape[0]]])
    average = (starts + ends + 1) / 2.0  # ranks start+1 … end, averaged
    ranks = np.empty(values.shape[0])
    ranks[order] = np.repeat(average, ends - starts)
    return ranks


def auc(scores: FloatArray, labels: NDArray[np.bool_]) -> float:
    """Area under the ROC curve of ``scores`` (n,) for ``labels`` (n,) (True positive), ties
    averaged; NaN without both classes."""
    scores = np.asarray(scores, dtype=np.float64)
    labels = np.asarray(labels, dtype=bool)
    n_pos = int(np.count_nonzero(labels))
    n_neg = labels.shape[0] - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = _ranks(scores)
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def truth_on_lattice(
    truth: TruthMap, map_from_odom: FloatArray, resolution: float
) -> tuple[NDArray[np.int64], NDArray[np.int8]]:
    """The truth coarsened to the odom lattice of cell size ``resolution`` metres.

    Args:
        truth: the ground-truth grid (in ``map``).
        map_from_odom: (3,) the odom frame's pose in ``map``.
        resolution: the lattice's cell size, metres.

    Returns:
        ``(cells, labels)``: (n, 2) lattice col, row of every cell that covers part of the truth's
        grid; (n,) int8 1 occupied, 0 free, -1 unknown.
    """
    height, width = truth.data.shape
    corners = (
        np.array([[0.0, 0.0], [width, 0.0], [0.0, height], [width, height]]) * truth.resolution
    )
    odom_from_truth = se2.compose(se2.invert(map_from_odom), truth.origin)
    in_odom = se2.transform_points(odom_from_truth, corners)
    first = np.floor(in_odom.min(axis=0) / resolution).astype(np.int64)
    last = np.floor(in_odom.max(axis=0) / resolution).astype(np.int64)
    cols, rows = np.meshgrid(np.arange(first[0], last[0] + 1), np.arange(first[1], last[1] + 1))
    cells = np.stack([cols.ravel(), rows.ravel()], axis=1)
    k = max(2, math.ceil(2.0 * resolution / truth.resolution - 1e-9) + 1)
    offsets = np.linspace(_INSET, 1.0 - _INSET, k) * resolution
    sub = np.stack(np.meshgrid(offsets, offsets), axis=-1).reshape(-1, 2)  # (k², 2) x, y
    to_truth = se2.invert(odom_from_truth)
    labels = np.empty(cells.shape[0], dtype=np.int8)
    for start in range(0, cells.shape[0], _CHUNK):
        part = cells[start : start + _CHUNK]
        points = se2.transform_points(to_truth, part[:, None, :] * resolution + sub[None, :, :])
        col = np.floor(points[..., 0] / truth.resolution).astype(np.int64)
        row = np.floor(points[..., 1] / truth.resolution).astype(np.int64)
        inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        values = np.where(
            inside, truth.data[np.clip(row, 0, height - 1), np.clip(col, 0, width - 1)], -1
        )
        occupied = (values >= 50).any(axis=1)
        free = ((values >= 0) & (values < 50)).all(axis=1)
        labels[start : start + _CHUNK] = np.where(occupied, 1, np.where(free, 0, -1))
    known = labels >= 0
    return cells[known], labels[known]


@dataclass(frozen=True)
class MapScores:
    """A map's :func:`scores` (module docstring; NaN where undefined), typed from their JSON."""

    auc: float
    brier: float
    occupied_called_occupied: float
    free_called_free: float
    observed: float
    cells: int
    occupied_cells: int
    free_cells: int
    observed_cells: int

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> MapScores:
        """The scores as :func:`scores` gives them (``convert``'s ground-truth report)."""
        return cls(**{f.name: data[f.name] for f in fields(cls)})

    def to_json(self) -> dict[str, float | int]:
        """The keys of :func:`scores`, in its order."""
        return asdict(self)


def score_map(
    probabilities: FloatArray,
    observed: NDArray[np.bool_],
    origin: FloatArray,
    resolution: float,
    *,
    truth: TruthMap,
    map_from_odom: FloatArray,
) -> dict[str, float | int]:
    """The map score of a fused map on the truth (module docstring).

    Args:
        probabilities: (h, w) P(occupied) of the map's cells.
        observed: (h, w) which cells some reading covered.
        origin: (2,) x, y of cell (0, 0)'s corner in odom, metres, a lattice corner.
        resolution: the cell size, metres.
        truth: the ground truth; map_from_odom: (3,) the odom frame's pose in ``map``.
    """
    cells, labels = truth_on_lattice(truth, map_from_odom, resolution)
    p = np.full(cells.shape[0], 0.5)
    seen = np.zeros(cells.shape[0], dtype=bool)
    height, width = probabilities.shape
    corner = np.rint(np.asarray(origin, dtype=np.float64) / resolution).astype(np.int64)
    col, row = cells[:, 0] - corner[0], cells[:, 1] - corner[1]
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    ci, ri = col[inside], row[inside]
    seen[inside] = observed[ri, ci]
    p[inside] = np.where(seen[inside], probabilities[ri, ci], 0.5)
    return scores(p, labels == 1, seen)


def scores(
    p: FloatArray, occupied: NDArray[np.bool_], observed: NDArray[np.bool_]
) -> dict[str, float | int]:
    """The scores of cells of known truth: ``p`` (n,) (0.5 where unobserved), truth ``occupied``
    (n,), ``observed`` (n,)."""
    nan = float("nan")
    free = ~occupied
    obs_occ, obs_free = occupied & observed, free & observed
    n = int(p.shape[0])
    return {
        "auc": auc(p, occupied),
        "brier": float(np.mean((p - occupied) ** 2)) if n else nan,
        "occupied_called_occupied": float(np.mean(p[obs_occ] > 0.5)) if obs_occ.any() else nan,
        "free_called_free": float(np.mean(p[obs_free] < 0.5)) if obs_free.any() else nan,
        "observed": float(np.mean(observed)) if n else nan,
        "cells": n,
        "occupied_cells": int(np.count_nonzero(occupied)),
        "free_cells": int(np.count_nonzero(free)),
        "observed_cells": int(np.count_nonzero(observed)),
    }
