"""Scores of occupancy probabilities on labelled cells: Brier, log-loss, expected calibration error.

Only labelled cells count (label 0 free or 1 hit; -1 unknown is skipped); each labelled cell is
one prediction. With ``p`` the predicted probability (clipped to [0, 1]) and ``y`` the label, over
the ``n`` labelled cells:

* Brier score ``(1/n) Σ (p − y)²``;
* log-loss ``−(1/n) Σ [y ln p̃ + (1 − y) ln(1 − p̃)]`` with ``p̃ = clip(p, ε, 1 − ε)``,
  ``ε = LOG_LOSS_EPS = 1e-3``, so one confident miss costs at most ln 1000 ≈ 6.9 nats, as occupancy
  maps clamp their probabilities;
* expected calibration error with ``ECE_BINS = 10`` equal-width bins of ``p`` (``[0, 0.1)``, …,
  ``[0.9, 1]``): ``Σ_k (n_k / n) |ȳ_k − p̄_k|``.

:class:`ScoreAccumulator` sums these in chunks and per group (range bin) so that large sample sets
are scored without holding every prediction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.samples import HIT, UNKNOWN
from ..errors import InputError

FloatArray = NDArray[np.float64]

LOG_LOSS_EPS = 1e-3
ECE_BINS = 10


@dataclass(frozen=True)
class Score:
    """Scores over ``n_labels`` labelled cells (NaN when there are none)."""

    n_labels: int
    brier: float
    log_loss: float
    ece: float

    def to_json(self, *, count: bool = False) -> dict[str, float]:
        """``{"brier", "log_loss", "ece"}``, and ``"n_labels"`` with ``count``."""
        out = {"brier": self.brier, "log_loss": self.log_loss, "ece": self.ece}
        return {**out, "n_labels": self.n_labels} if count else out


class ScoreAccumulator:
    """Sums for the scores of ``n_groups`` groups (e.g. range bins), added chunk by chunk."""

    def __init__(self, n_groups: int = 1) -> None:
        self.n_groups = n_groups
        self.count = np.zeros(n_groups)
        self.squared = np.zeros(n_groups)
        self.log = np.zeros(n_groups)
        self.bin_count = np.zeros((n_groups, ECE_BINS))
        self.bin_p = np.zeros((n_groups, ECE_BINS))
        self.bin_y = np.zeros((n_groups, ECE_BINS))

    def add(
        self,
        probabilities: NDArray[np.floating],
        labels: NDArray[np.int8],
        groups: NDArray[np.integer] | None = None,
    ) -> None:
        """Add predictions.

        Args:
            probabilities: (b, cells, cells) predicted ``P(occupied)``.
            labels: (b, cells, cells) int8: -1 unknown, 0 free, 1 hit.
            groups: (b,) group of each sample in ``[0, n_groups)`` (default all 0).
        """
        if probabilities.shape != labels.shape:
            raise InputError(f"predictions {probabilities.shape} and labels {labels.shape} differ")
        mask = labels != UNKNOWN
        p = np.clip(np.asarray(probabilities, dtype=np.float64)[mask], 0.0, 1.0)
        y = (labels[mask] == HIT).astype(np.float64)
        if groups is None:
            g = np.zeros(p.shape[0], dtype=np.int64)
        else:
            expanded = np.broadcast_to(
                np.asarray(groups, dtype=np.int64).reshape((-1,) + (1,) * (labels.ndim - 1)),
                labels.shape,
            )
            g = expanded[mask]
        n = self.n_groups
        self.count += np.bincount(g, minlength=n)
        self.squared += np.bincount(g, weights=(p - y) ** 2, minlength=n)
        pc = np.clip(p, LOG_LOSS_EPS, 1.0 - LOG_LOSS_EPS)
        self.log -= np.bincount(g, weights=y * np.log(pc) + (1.0 - y) * np.log1p(-pc), minlength=n)
        k = g * ECE_BINS + np.minimum((p * ECE_BINS).astype(np.int64), ECE_BINS - 1)
        size = n * ECE_BINS
        self.bin_count += np.bincount(k, minlength=size).reshape(n, ECE_BINS)
        self.bin_p += np.bincount(k, weights=p, minlength=size).reshape(n, ECE_BINS)
        self.bin_y += np.bincount(k, weights=y, minlength=size).reshape(n, ECE_BINS)

    def add_counts(
        self,
        probabilities: NDArray[np.floating],
        labelled: NDArray[np.floating],
        hits: NDArray[np.floating],
        groups: NDArray[np.integer],
    ) -> None:
        """Add predictions made once per distinct reading for every label it holds.

        Args:
            probabilities: (U, cells, cells) or (U, k) predicted ``P(occupied)`` at each reading.
            labelled, hits: the same shape: labelled cells and hits at each reading.
            groups: (U,) group of each reading.
        """
        rows = len(groups)
        p = np.clip(np.asarray(probabilities, dtype=np.float64), 0.0, 1.0).reshape(-1)
        n = np.asarray(labelled, dtype=np.float64).reshape(-1)
        k = np.asarray(hits, dtype=np.float64).reshape(-1)
        g = np.repeat(np.asarray(groups, dtype=np.int64), p.shape[0] // max(rows, 1))
        size = self.n_groups
        self.count += np.bincount(g, weights=n, minlength=size)
        self.squared += np.bincount(g, weights=n * p * p - 2.0 * k * p + k, minlength=size)
        pc = np.clip(p, LOG_LOSS_EPS, 1.0 - LOG_LOSS_EPS)
        log = k * np.log(pc) + (n - k) * np.log1p(-pc)
        self.log -= np.bincount(g, weights=log, minlength=size)
        b = g * ECE_BINS + np.minimum((p * ECE_BINS).astype(np.int64), ECE_BINS - 1)
        total = size * ECE_BINS
        self.bin_count += np.bincount(b, weights=n, minlength=total).reshape(size, ECE_BINS)
        self.bin_p += np.bincount(b, weights=n * p, minlength=total).reshape(size, ECE_BINS)
        self.bin_y += np.bincount(b, weights=k, minlength=total).reshape(size, ECE_BINS)

    def score(self, group: int | None = None) -> Score:
        """Scores of one group, or of all together (``None``)."""
        pick = slice(None) if group is None else slice(group, group + 1)
        n = float(self.count[pick].sum())
        if n == 0:
            return Score(0, float("nan"), float("nan"), float("nan"))
        gap = np.abs(self.bin_y[pick].sum(axis=0) - self.bin_p[pick].sum(axis=0))
        return Score(
            round(n),
            float(self.squared[pick].sum()) / n,
            float(self.log[pick].sum()) / n,
            float(gap.sum()) / n,
        )


def score(probabilities: NDArray[np.floating], labels: NDArray[np.int8]) -> Score:
    """Brier, log-loss and ECE of predictions (b, cells, cells) against labels of the same shape."""
    acc = ScoreAccumulator()
    acc.add(probabilities, labels)
    return acc.score()


def brier_score(probabilities: NDArray[np.floating], labels: NDArray[np.int8]) -> float:
    """Masked Brier score (mean squared error over labelled cells)."""
    return score(probabilities, labels).brier


def log_loss(probabilities: NDArray[np.floating], labels: NDArray[np.int8]) -> float:
    """Masked log-loss in nats, probabilities clipped to ``[LOG_LOSS_EPS, 1 − LOG_LOSS_EPS]``."""
    return score(probabilities, labels).log_loss


def expected_calibration_error(
    probabilities: NDArray[np.floating], labels: NDArray[np.int8]
) -> float:
    """Masked ECE with ``ECE_BINS`` equal-width probability bins."""
    return score(probabilities, labels).ece
