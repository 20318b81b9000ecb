"""The ``delta`` optimiser: the paper's generalised delta rule, one sample at a time.

Each sample's squared error over its labelled cells is back-propagated and every parameter moves
by ``−γ ∂e/∂θ`` (paper eq. 4.2, §4.5). The same step serves run-time adaptation
(:meth:`~sonarcal.models.network.RBFNetwork.partial_fit`). See docs/models.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.progress import ProgressFn
from .rangestats import InputAxis, RangeStats
from .rbf import BIAS, MIN_WIDTH, FitSettings, Tracker, design, max_width

FloatArray = NDArray[np.float64]

BLOCK = 256  # samples between weight-decay and width-floor updates


@dataclass(frozen=True)
class SparseSamples:
    """Training samples for the per-sample rule: positions and each sample's labelled cells."""

    z: FloatArray  # (n,) positions in centre spacings from the axis' low end
    indptr: NDArray[np.int64]  # (n + 1,)
    cells: NDArray[np.int64]  # (nnz,) flat cell index
    targets: FloatArray  # (nnz,)


def sparse_samples(
    axis: InputAxis,
    ranges: NDArray[np.floating],
    mask: NDArray[np.bool_],
    targets: NDArray[np.floating] | NDArray[np.int8],
) -> SparseSamples:
    """Each sample's labelled cells and targets, row by row (CSR).

    Args:
        axis: the input axis; ranges: (n,) metres.
        mask: (n, cells, cells) True where labelled.
        targets: (n, cells, cells): 0/1 labels (int8) or real targets; read where ``mask``.
    """
    n = mask.shape[0]
    flat = np.flatnonzero(mask)
    rows, cells = np.divmod(flat, mask.size // max(n, 1))
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
    values = np.asarray(targets).reshape(-1)[flat]
    z = (axis.positions(np.asarray(ranges)) - axis.low) / axis.spacing
    return SparseSamples(
        z, indptr.astype(np.int64), cells.astype(np.int64), values.astype(np.float64)
    )


@dataclass
class DeltaState:
    """Mutable parameters for the per-sample rule (input in centre spacings)."""

    centres: FloatArray  # (H,)
    widths: FloatArray  # (H,)
    weights_t: FloatArray  # (C, H): one row per cell, so a sample's cells are a row gather

    def params(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self.centres.copy(), self.widths.copy(), self.weights_t.T.copy()

    def epoch(
        self,
        data: SparseSamples,
        order: NDArray[np.int64],
        rate: float,
        learn_centres: bool,
        *,
        decay: float = 0.0,
    ) -> None:
        """One pass of the generalised delta rule over ``order``.

        Args:
            data: the samples' labelled cells; order: (m,) indices into them, in visit order.
            rate: the learning rate γ.
            learn_centres: also move the centres.
            decay: per-sample weight decay ``2γλ/n`` of a ridge ``λ`` over ``n`` samples. It and
                the width bounds are applied once per :data:`BLOCK` samples: the factor differs
                from 1 by about 1e-5 (γ = 0.002, λ = 100, n = 80k), so grouping changes nothing
                measurable.
        """
        z, indptr = data.z.tolist(), data.indptr.tolist()
        cells, targets = data.cells, data.targets
        centres, widths, weights_t = self.centres, self.widths, self.weights_t
        step = 2.0 * rate
        todo = order.tolist()
        for first in range(0, len(todo), BLOCK):
            for n in todo[first : first + BLOCK]:
                a, b = indptr[n], indptr[n + 1]
                if a == b:
                    continue
                idx = cells[a:b]
                offset = z[n] - centres
                scaled = offset / widths
                squared = scaled * scaled
                hidden = np.exp(-0.5 * squared)
                rows = weights_t[idx]  # (k, H)
                error = targets[a:b] - (rows @ hidden + BIAS)  # (k,)
                back = (error @ rows) * hidden * step  # (H,) = −γ ∂e/∂h · h
                weights_t[idx] = rows + (step * error)[:, None] * hidden
                if learn_centres:
                    centres += back * scaled / widths
                widths += back * squared / widths
            if decay:
                weights_t *= (1.0 - decay) ** min(BLOCK, len(todo) - first)
            np.clip(widths, MIN_WIDTH, max_width(widths.shape[0]), out=widths)


def fit_delta(
    data: SparseSamples,
    train: RangeStats,
    val: RangeStats | None,
    init: tuple[FloatArray, FloatArray],
    settings: FitSettings,
    *,
    start: float,
    progress: ProgressFn,
) -> tuple[tuple[FloatArray, ...], dict[str, list[float]]]:
    """Epochs of the delta rule from zero weights; the step halves after an epoch without gain.

    Args:
        data: the training samples' labelled cells; train, val: statistics for the losses.
        init: (centres, widths) (H,) in centre spacings.
        settings: epochs, patience, learning_rate, ridge (weight decay; None: none), seed.
        start: ``time.perf_counter()`` when fitting began; progress: called every epoch.

    Returns:
        ``((centres, widths, weights (H, C)), history)`` of the best validation epoch.
    """
    rng = np.random.default_rng(settings.seed)
    n_cells = train.counts.shape[1]
    state = DeltaState(init[0].copy(), init[1].copy(), np.zeros((n_cells, init[0].shape[0])))
    train_z = (train.positions - train.axis.low) / train.axis.spacing
    tracker = Tracker(val, settings.patience, settings.epochs, start, progress)

    def train_loss() -> float:
        out = BIAS + design(train_z, state.centres, state.widths) @ state.weights_t.T
        return train.sse(out) / max(train.n_labels, 1)

    tracker.record(0, train_loss(), state.params())
    rate = settings.learning_rate
    for epoch in range(1, settings.epochs + 1):
        order = rng.permutation(data.z.shape[0])
        decay = 2.0 * rate * (settings.ridge or 0.0) / max(data.z.shape[0], 1)
        state.epoch(data, order, rate, settings.learn_centres, decay=decay)
        if tracker.record(epoch, train_loss(), state.params()):
            break
        if tracker.since_best:  # no better validation loss this epoch: halve the step
            rate *= 0.5
    return tracker.best(), tracker.history
