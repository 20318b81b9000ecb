"""The paper's radial-basis-function network as an estimator (van Dam, Kröse & Groen §4).

One input (the reading, placed on the input axis of :mod:`sonarcal.models.rangestats`), ``H``
Gaussian hidden units ``h_j(x) = exp(−(x − c_j)² / (2 σ_j²))`` and ``cells²`` identity outputs
``o_i(x) = 0.5 + Σ_j w_ji h_j(x)`` with the bias fixed at 0.5. Learned: widths ``σ_j`` and weights
``w_ji`` (and the centres ``c_j`` with ``learn_centres``) on the masked summed squared error
``Σ_n Σ_i m_ni (t_ni − o_i(x_n))²`` (unknown cells contribute nothing).

* ``optimizer="fast"``: variable projection. For given widths the weights are the exact per-cell
  masked ridge least-squares solution; the widths (log-parametrised) follow BFGS with a backtracking
  line search on that reduced objective, whose gradient is the full gradient at the optimal weights.
  Everything runs on :class:`~sonarcal.models.rangestats.RangeStats`, so a step costs the same for
  any n.
* ``optimizer="delta"``: the paper's generalised delta rule, one sample at a time, weights and
  widths by back-propagation of the sample's squared error, samples shuffled each epoch.

Both keep the parameters with the lowest validation loss (the last ``validation_fraction`` of the
samples in time order) and stop after ``patience`` steps without improvement. The optimisers live
in :mod:`sonarcal.models.fastfit` and :mod:`sonarcal.models.deltarule`, what they share in
:mod:`sonarcal.models.rbf`.
"""

from __future__ import annotations

import time
from typing import Any, Literal, Self

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid
from ..core.progress import ProgressFn, no_progress
from ..core.samples import UNKNOWN, Samples, SensorLimits
from ..errors import InputError
from .deltarule import DeltaState, fit_delta, sparse_samples
from .fastfit import fit_fast
from .rangestats import InputAxis, RangeStats, stats_from_labels, stats_from_targets
from .rbf import BIAS, DEFAULT_LEARNING_RATE, FitSettings, design

FloatArray = NDArray[np.float64]
Optimizer = Literal["fast", "delta"]

_DEFAULTS: dict[str, dict[str, Any]] = {
    "fast": {"epochs": 200, "patience": 5},
    "delta": {"epochs": 40, "patience": 3},
}


def training_count(n: int, validation_fraction: float) -> int:
    """Samples in the training part: the first ``n − round(f·n)`` in time order."""
    return n - round(validation_fraction * n)


def time_split(samples: Samples, validation_fraction: float) -> tuple[Samples, Samples]:
    """(training, validation): validation is the last fraction of the samples by stamp."""
    order = np.argsort(samples.stamps, kind="stable")
    k = training_count(len(samples), validation_fraction)
    return samples.select(order[:k]), samples.select(order[k:])


class RBFNetwork:
    """The paper's RBF network; hyper-parameters in the constructor, learned state in ``*_``.

    Args:
        hidden: number of Gaussian hidden units (≥ 4: two of them sit at ``±inf``).
        optimizer: ``"fast"`` (variable projection, default) or ``"delta"`` (the paper's rule).
        learn_centres: also learn the centres (default: fixed, evenly spread).
        learning_rate: delta-rule step γ in ``Δw = 2γ (t − o) ∂o/∂w`` (input in centre spacings).
        epochs: most width steps (fast) or passes over the samples (delta); default 200 / 40.
        ridge: penalty ``ridge·‖W‖²`` on the summed squared error. fast: ``None`` chooses it on
            the validation part from :data:`~sonarcal.models.fastfit.RIDGE_GRID` (10 without one);
            delta: ``None`` is the paper's rule (no penalty), a number adds the weight decay.
        validation_fraction: the last fraction of the samples, in time order, kept for validation.
        patience: steps without a lower validation loss before stopping; default 5 / 3.
        seed: seeds the delta rule's sample order.

    Learned attributes (after :meth:`fit`): ``axis_``
    (:class:`~sonarcal.models.rangestats.InputAxis`), ``grid_``, ``centres_`` and ``widths_`` (H,)
    metres, ``weights_`` (H, cells, cells), ``ridge_`` (the penalty used), ``history_`` (lists
    ``step``, ``train_loss`` (mean squared error), ``validation_loss`` (Brier of the clipped
    outputs), ``seconds`` since ``fit()`` started), ``n_train_``, ``n_validation_``. The parameters
    kept are those of the step with the lowest validation loss.
    """

    def __init__(
        self,
        hidden: int = 20,
        *,
        optimizer: Optimizer = "fast",
        learn_centres: bool = False,
        learning_rate: float = DEFAULT_LEARNING_RATE,
        epochs: int | None = None,
        ridge: float | None = None,
        validation_fraction: float = 0.2,
        patience: int | None = None,
        seed: int = 0,
    ) -> None:
        if optimizer not in _DEFAULTS:
            raise InputError(f"optimizer must be 'fast' or 'delta', got {optimizer!r}")
        if not (isinstance(hidden, int) and hidden >= 4):
            raise InputError(f"--hidden must be an integer >= 4, got {hidden!r}")
        if not (np.isfinite(learning_rate) and learning_rate > 0):
            raise InputError(f"--learning-rate must be positive, got {learning_rate!r}")
        if not (0.0 <= validation_fraction < 1.0):
            raise InputError(
                f"--validation-fraction must be in [0, 1), got {validation_fraction!r}"
            )
        if epochs is not None and epochs < 0:
            raise InputError(f"--epochs must be >= 0, got {epochs!r}")
        if ridge is not None and not (np.isfinite(ridge) and ridge > 0):
            raise InputError(f"ridge must be positive (or None), got {ridge!r}")
        self.hidden = hidden
        self.optimizer: Optimizer = optimizer
        self.learn_centres = learn_centres
        self.learning_rate = float(learning_rate)
        self.epochs = int(_DEFAULTS[optimizer]["epochs"] if epochs is None else epochs)
        self.ridge = None if ridge is None else float(ridge)
        self.validation_fraction = float(validation_fraction)
        self.patience = int(_DEFAULTS[optimizer]["patience"] if patience is None else patience)
        self.seed = int(seed)

    def input_axis(self, sensor: SensorLimits) -> InputAxis:
        """The axis the network's inputs (and the baselines' statistics) are on."""
        return InputAxis(sensor.min_range, sensor.max_range, self.hidden)

    def hyper_parameters(self) -> dict[str, Any]:
        """The constructor's arguments, as stored in a model file."""
        return {
            "hidden": self.hidden,
            "optimizer": self.optimizer,
            "learn_centres": self.learn_centres,
            "learning_rate": self.learning_rate,
            "epochs": self.epochs,
            "ridge": self.ridge,
            "validation_fraction": self.validation_fraction,
            "patience": self.patience,
            "seed": self.seed,
        }

    # ------------------------------------------------------------------ fitting

    def fit(self, samples: Samples, *, progress: ProgressFn = no_progress) -> Self:
        """Fit on binary labels; the validation part is the last samples by stamp."""
        start = time.perf_counter()
        order = np.argsort(samples.stamps, kind="stable")
        labels = samples.labels[order]
        mask = labels != UNKNOWN
        return self._fit(
            samples.ranges[order],
            mask,
            lambda axis, rng, part: stats_from_labels(axis, rng, labels[part]),
            labels,  # labelled cells hold exactly their 0/1 target
            grid=samples.grid,
            sensor=samples.sensor,
            progress=progress,
            start=start,
        )

    def fit_targets(
        self,
        ranges: NDArray[np.floating],
        targets: NDArray[np.floating],
        mask: NDArray[np.bool_],
        *,
        grid: Grid,
        sensor: SensorLimits,
        progress: ProgressFn = no_progress,
    ) -> Self:
        """Fit on real targets (n, cells, cells) in [0, 1] where ``mask``; arrays in time order."""
        start = time.perf_counter()
        t = np.asarray(targets, dtype=np.float64)
        return self._fit(
            np.asarray(ranges),
            mask,
            lambda axis, rng, part: stats_from_targets(axis, rng, t[part], mask[part]),
            t,
            grid=grid,
            sensor=sensor,
            progress=progress,
            start=start,
        )

    def _fit(
        self,
        ranges: NDArray[np.floating],
        mask: NDArray[np.bool_],
        make_stats: Any,
        dense_targets: NDArray[np.floating] | NDArray[np.int8],
        *,
        grid: Grid,
        sensor: SensorLimits,
        progress: ProgressFn,
        start: float,
    ) -> Self:
        n = ranges.shape[0]
        if mask.shape != (n, grid.cells, grid.cells):
            raise InputError(f"labels {mask.shape} do not match {n} ranges on a {grid.cells}² grid")
        axis = self.input_axis(sensor)
        n_train = training_count(n, self.validation_fraction)
        if n_train < 1 or not mask[:n_train].any():
            raise InputError(
                "the training part of the samples has no labelled cells; nothing to learn"
            )
        train_part, val_part = slice(0, n_train), slice(n_train, n)
        train = make_stats(axis, ranges[train_part], train_part)
        val = make_stats(axis, ranges[val_part], val_part) if n_train < n else None
        if self.optimizer == "fast":
            return self.fit_stats(
                train,
                val,
                n_train=n_train,
                n_validation=n - n_train,
                grid=grid,
                progress=progress,
                start=start,
            )
        if val is not None and val.n_labels == 0:
            val = None
        data = sparse_samples(axis, ranges[train_part], mask[train_part], dense_targets[train_part])
        params, history = fit_delta(
            data, train, val, self._init(), self._settings(), start=start, progress=progress
        )
        self.ridge_ = self.ridge or 0.0
        return self._fitted(axis, grid, params, history, (n_train, n - n_train))

    def fit_stats(
        self,
        train: RangeStats,
        val: RangeStats | None,
        *,
        n_train: int,
        n_validation: int,
        grid: Grid,
        progress: ProgressFn = no_progress,
        start: float | None = None,
    ) -> Self:
        """Fit (``fast`` only) on the statistics of the training and validation parts, of
        ``n_train`` and ``n_validation`` samples (the counts the meta records); ``start``: the
        ``time.perf_counter()`` the history's seconds count from (default: now).

        Raises:
            InputError: the ``delta`` optimiser (it needs the samples themselves).
        """
        if self.optimizer != "fast":
            raise InputError(
                "the delta rule trains on the samples themselves, one at a time: give samples "
                "files, not statistics files (or use --optimizer fast)"
            )
        start = time.perf_counter() if start is None else start
        if val is not None and val.n_labels == 0:
            val = None
        params, history, self.ridge_ = fit_fast(
            train, val, self._init(), self._settings(), start=start, progress=progress
        )
        return self._fitted(train.axis, grid, params, history, (n_train, n_validation))

    def _init(self) -> tuple[FloatArray, FloatArray]:
        """(centres, widths) (H,) in centre spacings: evenly spread, half a spacing wide."""
        return np.arange(self.hidden, dtype=np.float64), np.full(self.hidden, 0.5)

    def _settings(self) -> FitSettings:
        return FitSettings(
            epochs=self.epochs,
            patience=self.patience,
            learn_centres=self.learn_centres,
            ridge=self.ridge,
            learning_rate=self.learning_rate,
            seed=self.seed,
        )

    def _fitted(
        self,
        axis: InputAxis,
        grid: Grid,
        params: tuple[FloatArray, ...],
        history: dict[str, list[float]],
        counts: tuple[int, int],
    ) -> Self:
        self._set(axis, grid, params)
        self.history_ = history
        self.n_train_, self.n_validation_ = counts
        return self

    def _set(self, axis: InputAxis, grid: Grid, params: tuple[FloatArray, ...]) -> None:
        z_centres, z_widths, weights = params
        self.axis_ = axis
        self.grid_ = grid
        self.centres_ = axis.low + z_centres * axis.spacing
        self.widths_ = z_widths * axis.spacing
        self.weights_ = weights.reshape(self.hidden, grid.cells, grid.cells).copy()

    @classmethod
    def from_parameters(
        cls,
        axis: InputAxis,
        grid: Grid,
        centres: FloatArray,
        widths: FloatArray,
        weights: FloatArray,
        **hyper: Any,
    ) -> RBFNetwork:
        """A fitted network from stored parameters (centres, widths (H,) m; weights (H, c, c))."""
        net = cls(**hyper)
        h = net.hidden
        if (
            centres.shape != (h,)
            or widths.shape != (h,)
            or weights.shape != (h, grid.cells, grid.cells)
        ):
            raise InputError(
                f"network arrays have shapes {centres.shape}, {widths.shape}, {weights.shape}; "
                f"expected ({h},), ({h},), ({h}, {grid.cells}, {grid.cells})"
            )
        if not (
            np.all(np.isfinite(weights)) and np.all(widths > 0) and np.all(np.isfinite(centres))
        ):
            raise InputError("network arrays hold non-finite values or non-positive widths")
        z = ((centres - axis.low) / axis.spacing, widths / axis.spacing)
        net._set(axis, grid, (*z, weights.reshape(h, -1).astype(np.float64)))
        net.history_ = {"step": [], "train_loss": [], "validation_loss": [], "seconds": []}
        return net

    # --------------------------------------------------------------- prediction

    def _check_fitted(self) -> None:
        if not hasattr(self, "weights_"):
            raise InputError("this RBFNetwork is not fitted yet; call fit() first")

    def _z_params(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        axis = self.axis_
        return (
            (self.centres_ - axis.low) / axis.spacing,
            self.widths_ / axis.spacing,
            self.weights_.reshape(self.hidden, -1),
        )

    def predict(self, ranges: NDArray[np.floating]) -> FloatArray:
        """``P(cell occupied | s)``.

        Args:
            ranges: (n,) metres, ``+inf`` no echo, ``-inf`` too close.

        Returns:
            (n, cells, cells) float64 outputs clipped to [0, 1].
        """
        self._check_fitted()
        centres, widths, weights = self._z_params()
        z = (self.axis_.positions(np.asarray(ranges)) - self.axis_.low) / self.axis_.spacing
        out = BIAS + design(z, centres, widths) @ weights
        cells = self.grid_.cells
        return np.clip(out, 0.0, 1.0).reshape(z.shape[0], cells, cells)

    def partial_fit(
        self,
        ranges: NDArray[np.floating],
        targets: NDArray[np.floating],
        mask: NDArray[np.bool_],
        *,
        learning_rate: float,
    ) -> Self:
        """Online adaptation: one delta-rule step per reading, in the order given.

        Args:
            ranges: (b,) metres.
            targets: (b, cells, cells) in [0, 1] (e.g. a fused map's probabilities).
            mask: (b, cells, cells) True where the target is to be learned.
            learning_rate: γ of the delta rule.
        """
        self._check_fitted()
        cells = self.grid_.cells
        if np.shape(targets) != (len(ranges), cells, cells) or np.shape(mask) != np.shape(targets):
            raise InputError(
                f"partial_fit needs targets and mask of shape ({len(ranges)}, {cells}, {cells})"
            )
        t = np.clip(np.asarray(targets, dtype=np.float64), 0.0, 1.0)
        data = sparse_samples(self.axis_, np.asarray(ranges), np.asarray(mask, dtype=bool), t)
        centres, widths, weights = self._z_params()
        state = DeltaState(centres.copy(), widths.copy(), weights.T.copy())
        state.epoch(data, np.arange(data.z.shape[0]), float(learning_rate), self.learn_centres)
        self._set(self.axis_, self.grid_, state.params())
        return self
