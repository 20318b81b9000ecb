"""Where a reading carries information about a cell, learned from sense-and-drive labels (issue 11).

Pure numpy. A learned inverse sensor model ``P(c | s)`` also encodes the training worlds'
correlations ("near a wall, more wall around"): cells far off the beam get ``P(c | s) ≠ P(c)``
for every finite reading, and fused over thousands of readings of a mapping drive that evidence
piles up (docs/maps.md measures it). :func:`information_mask` keeps only the cells whose label
depends on the reading enough to pay for the dependence: the **penalised mutual information**
between the range bin of ``s`` and the cell's label,

``I(c) = Σ_b n_b(c) [H(π̂(c)) − H(p̂_b(c))] / Σ_b n_b(c)``,

with ``n_b(c)`` the labels of cell ``c`` among readings in range bin ``b``, ``p̂_b`` and ``π̂`` the
occupied frequencies per bin and overall, each smoothed with the Krichevsky–Trofimov estimator
``(k + ½) / (n + 1)``. The smoothing charges every bin with few labels, so ``I(c) > 0`` only where
the data show a dependence beyond what chance gives; the mask is ``I(c) > 0`` (above a floor of
rounding). Bins: ``bin_width``
over ``[min_range, max_range]`` plus one for ``+inf`` and one for ``-inf``. No hand-set cone: on
the simulator's sonar the mask comes out as a narrow beam ahead of the sensor, out to where the
labels thin out (with 8 000 episodes about 1.75 m at 0.25 m bins, 1 m at 0.1 m bins: finer bins
charge the dependence more; docs/maps.md measures which maps better).

:class:`FusionPolicy` is how ``train`` records, and ``convert`` applies, a learned model's
evidence in a map: only the mask's cells; each reading weighed by how new its view is (readings of
one wall from one place are not independent: :mod:`sonarcal.maps.novelty`), times a temper; a
no-echo reading counting or not. Its defaults are what the map benchmark's calibration mapping
drives chose (never its test drives; docs/maps.md).

**A ring's pooled model.** ``t`` alike transducers' samples pooled are ``t`` times one sensor's:
the penalty above shrinks with the counts, so the mask would grow with the ring (54 cells for the
front eight's pooled samples against 8–17 for each transducer's own) and take in cells whose
weak dependence piles up over a drive; and a ring reads every place ``t`` times as often, from
views the novelty weights count apart. The policy of a model of ``t`` pooled transducers
therefore learns its mask from one transducer's share of the label counts and fuses at temper
``1 / t``: on the map benchmark's ring the calibration mapping drives scored that policy 0.836
(mean AUC − Brier) against 0.800 for the pooled counts' mask, and a temper of 0.3 only 0.004
better (docs/maps.md#a-sonar-ring; measured on that ring of eight only).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.samples import Samples
from ..core.trainstats import LabelTable

FloatArray = NDArray[np.float64]


def _entropy(p: FloatArray) -> FloatArray:
    return -(p * np.log(p) + (1.0 - p) * np.log(1.0 - p))


def range_bins(ranges: FloatArray, edges: FloatArray) -> NDArray[np.int64]:
    """Bin of each reading (n,): ``0 … B−1`` finite (clipped to the edges), ``B`` for ``+inf``,
    ``B + 1`` for ``-inf``; ``edges`` (B + 1,) metres."""
    count = edges.shape[0] - 1
    finite = np.clip(np.searchsorted(edges, ranges, side="right") - 1, 0, count - 1)
    return np.where(np.isposinf(ranges), count, np.where(np.isneginf(ranges), count + 1, finite))


def penalised_information(
    samples: Samples | LabelTable, *, bin_width: float = 0.25, share: float = 1.0
) -> FloatArray:
    """``I(c)`` (cells, cells) nats, the penalised mutual information of range bin and label,
    from ``share`` of the label counts (one transducer's share of a ring's pooled samples)."""
    table = samples if isinstance(samples, LabelTable) else LabelTable.from_samples(samples)
    sensor = table.sensor
    edges = np.arange(sensor.min_range, sensor.max_range + bin_width, bin_width)
    bins = range_bins(table.ranges, edges)
    shape = (edges.shape[0] + 1, *table.labelled.shape[1:])
    n, k = np.zeros(shape), np.zeros(shape)
    np.add.at(n, bins, table.labelled)
    np.add.at(k, bins, table.hits)
    n, k = n * share, k * share
    total, hits = n.sum(axis=0), k.sum(axis=0)
    overall = (hits + 0.5) / (total + 1.0)
    per_bin = (k + 0.5) / (n + 1.0)
    gain = (n * (_entropy(overall)[None] - _entropy(per_bin))).sum(axis=0)
    return np.asarray(gain / np.maximum(total, 1.0))


INFORMATION_FLOOR = 1e-9
"""nats: ``I(c)`` above this counts as positive. A cell whose labels all fall in one range bin has
``I(c) = 0`` exactly, which rounding (another CPU's ``log``) could lift to +1e-17."""


def information_mask(
    samples: Samples | LabelTable, *, bin_width: float = 0.25, share: float = 1.0
) -> NDArray[np.bool_]:
    """(cells, cells) True where the reading carries information about the cell (``I(c) > 0``;
    ``share``: of the label counts, see :func:`penalised_information`)."""
    information = penalised_information(samples, bin_width=bin_width, share=share)
    return np.asarray(information > INFORMATION_FLOOR)


MASK_BIN_WIDTH = 0.1
"""m: the mask's range bins (the calibration drives' choice of 0.05, 0.1, 0.25, 0.5 m)."""
NOVELTY_WINDOW = 100
"""Earlier readings a reading's view is compared with (10 s at 10 Hz; 0: no novelty weights)."""


@dataclass(frozen=True)
class FusionPolicy:
    """How a learned model's sensor grids enter a map.

    Attributes:
        mask: (cells, cells) True where a reading may change the map (:func:`information_mask`).
        temper: factor on each reading's evidence, in (0, 1].
        no_echo: whether a no-echo reading (``+inf``) adds evidence.
        bin_width: m, the range bins the mask was learned with.
        novelty_window: readings a reading is compared with for its novelty weight; 0: none.
    """

    mask: NDArray[np.bool_]
    temper: float = 1.0
    no_echo: bool = False
    bin_width: float = MASK_BIN_WIDTH
    novelty_window: int = NOVELTY_WINDOW

    def __post_init__(self) -> None:
        if not 0.0 < self.temper <= 1.0:
            raise ValueError(f"the temper must be in (0, 1], got {self.temper}")
        if self.novelty_window < 0:
            raise ValueError(f"the novelty window must be >= 0, got {self.novelty_window}")

    @classmethod
    def learned(cls, samples: Samples | LabelTable, *, transducers: int = 1) -> FusionPolicy:
        """The default policy learned from ``samples`` pooled over ``transducers`` alike
        transducers (a ring; 1: one sensor): the mask from one transducer's share of the labels,
        the temper ``1 / transducers`` (module docstring)."""
        share = 1.0 / max(transducers, 1)
        return cls(information_mask(samples, bin_width=MASK_BIN_WIDTH, share=share), temper=share)

    def weights(self) -> FloatArray:
        """(cells, cells) the factor on each cell's evidence: ``temper`` in the mask, else 0."""
        return np.where(self.mask, self.temper, 0.0)

    @property
    def mask_cells(self) -> int:
        """How many cells the mask lets a reading change."""
        return int(np.count_nonzero(self.mask))

    def to_json(self) -> dict[str, Any]:
        """What the model file's meta records (the mask is an array of its own)."""
        return {
            "temper": self.temper,
            "no_echo": self.no_echo,
            "bin_width": self.bin_width,
            "novelty_window": self.novelty_window,
            "mask_cells": self.mask_cells,
        }
