"""What the RBF network's two optimisers share: activations, validation loss, early stopping.

Parameters inside the optimisers are in *centre spacings*: a position ``x`` metres is
``z = (x − axis.low) / axis.spacing``, so the centres start at ``0, 1, …, H − 1`` and the widths
at 0.5 whatever the sensor's range.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.progress import ProgressFn
from .rangestats import RangeStats

FloatArray = NDArray[np.float64]

BIAS = 0.5
DEFAULT_LEARNING_RATE = 0.002
MIN_WIDTH = 0.02  # widths stay within [MIN_WIDTH, max_width(H)] centre spacings


@dataclass(frozen=True)
class FitSettings:
    """How long and how an optimiser runs (see :class:`~sonarcal.models.network.RBFNetwork`)."""

    epochs: int
    patience: int
    learn_centres: bool = False
    ridge: float | None = None
    learning_rate: float = DEFAULT_LEARNING_RATE
    seed: int = 0


def max_width(hidden: int) -> float:
    """Largest width in centre spacings: the length of the whole input axis."""
    return float(hidden - 1)


def design(z: FloatArray, centres: FloatArray, widths: FloatArray) -> FloatArray:
    """Hidden activations (n, H) for positions z (n,), centres and widths (H,), same units."""
    d = (z[:, None] - centres[None, :]) / widths[None, :]
    return np.exp(-0.5 * d * d)


def validation_loss(z: FloatArray, stats: RangeStats, params: tuple[FloatArray, ...]) -> float:
    """Masked mean squared error of the clipped outputs (the Brier score) on statistics at z."""
    centres, widths, weights = params
    outputs = np.clip(BIAS + design(z, centres, widths) @ weights, 0.0, 1.0)
    return stats.sse(outputs) / max(stats.n_labels, 1)


class Tracker:
    """Training curve, best-validation parameters and the early-stopping rule."""

    def __init__(
        self, val: RangeStats | None, patience: int, total: int, start: float, progress: ProgressFn
    ) -> None:
        self.val = val
        self.val_z = None if val is None else (val.positions - val.axis.low) / val.axis.spacing
        self.patience = patience
        self.total = total
        self.start = start
        self.progress = progress
        self.history: dict[str, list[float]] = {
            "step": [],
            "train_loss": [],
            "validation_loss": [],
            "seconds": [],
        }
        self.best_loss = np.inf
        self.best_params: tuple[FloatArray, ...] = ()
        self.best_tag = 0.0
        self.since_best = 0

    def validation_loss(self, params: tuple[FloatArray, ...]) -> float:
        if self.val is None or self.val_z is None:
            return float("nan")
        return validation_loss(self.val_z, self.val, params)

    def record(
        self,
        step: int,
        train_loss: float,
        params: tuple[FloatArray, ...],
        *,
        tag: float = 0.0,
        validation: float | None = None,
    ) -> bool:
        """Log one step (``tag``: the ridge in use); True when patience is exhausted.

        A step counts as an improvement when it lowers the best loss by more than 1e-6 of it.
        """
        if self.val is None:
            loss = train_loss
        else:
            loss = self.validation_loss(params) if validation is None else validation
        self.history["step"].append(float(step))
        self.history["train_loss"].append(float(train_loss))
        self.history["validation_loss"].append(
            float(loss) if self.val is not None else float("nan")
        )
        self.history["seconds"].append(time.perf_counter() - self.start)
        if loss < self.best_loss:
            self.since_best = 0 if loss < self.best_loss * (1.0 - 1e-6) else self.since_best + 1
            self.best_loss = loss
            self.best_params = tuple(np.array(p, copy=True) for p in params)
            self.best_tag = tag
        else:
            self.since_best += 1
        label = "validation" if self.val is not None else "training"
        self.progress(step, self.total, f"{label} loss {loss:.5f}")
        return self.since_best >= self.patience > 0 and self.val is not None

    def best(self) -> tuple[FloatArray, ...]:
        return self.best_params
