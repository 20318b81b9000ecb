"""The paper's radial-basis-function network as an estimator (van Dam, Kröse & Groen §4).

One input (the reading, placed on the input axis of :mod:`sonarcal.rangestats`), ``H`` Gaussian
hidden units ``h_j(x) = exp(−(x − c_j)² / (2 σ_j²))`` and ``cells²`` identity outputs
``o_i(x) = 0.5 + Σ_j w_ji h_j(x)`` with the bias fixed at 0.5. Learned: widths ``σ_j`` and weights
``w_ji`` (and the centres ``c_j`` with ``learn_centres``) on the masked summed squared error
``Σ_n Σ_i m_ni (t_ni − o_i(x_n))²`` (unknown cells contribute nothing).

* ``optimizer="fast"``: variable projection. For given widths the weights are the exact per-cell
  masked ridge least-squares solution; the widths (log-parametrised) follow BFGS with a backtracking
  line search on that reduced objective, whose gradient is the full gradient at the optimal weights.
  Everything runs on :class:`~sonarcal.rangestats.RangeStats`, so a step costs the same for any n.
* ``optimizer="delta"``: the paper's generalised delta rule, one sample at a time, weights and
  widths by back-propagation of the sample's squared error, samples shuffled each epoch.

Both keep the parameters with the lowest validation loss (the last ``validation_fraction`` of the
samples in time order) and stop after ``patience`` steps without improvement.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal, Self

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .grid import Grid
from .rangestats import InputAxis, RangeStats, stats_from_labels, stats_from_targets
from .reporting import ProgressFn, no_progress
from .samples import UNKNOWN, Samples, SensorLimits

FloatArray = NDArray[np.float64]
Optimizer = Literal["fast", "delta"]

BIAS = 0.5
_MIN_WIDTH = 0.02  # widths stay within [_MIN_WIDTH, max_width(H)] centre spacings
_BLOCK = 256  # delta rule: samples between weight-decay and width-floor updates
DEFAULT_RIDGE = 10.0
DEFAULT_LEARNING_RATE = 0.002
RIDGE_GRID = 10.0 ** np.arange(-2.0, 4.01, 0.5)  # candidates for the validation-chosen ridge
_DEFAULTS: dict[str, dict[str, Any]] = {
    "fast": {"epochs": 200, "patience": 5},
    "delta": {"epochs": 40, "patience": 3},
}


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
    n = mask.shape[0]
    flat = np.flatnonzero(mask)
    rows, cells = np.divmod(flat, mask.size // max(n, 1))
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
    values = np.asarray(targets).reshape(-1)[flat]
    z = (axis.positions(np.asarray(ranges)) - axis.low) / axis.spacing
    return SparseSamples(
        z, indptr.astype(np.int64), cells.astype(np.int64), values.astype(np.float64)
    )


def max_width(hidden: int) -> float:
    """Largest width in centre spacings: the length of the whole input axis."""
    return float(hidden - 1)


def training_count(n: int, validation_fraction: float) -> int:
    """Samples in the training part: the first ``n − round(f·n)`` in time order."""
    return n - round(validation_fraction * n)


def time_split(samples: Samples, validation_fraction: float) -> tuple[Samples, Samples]:
    """(training, validation): validation is the last fraction of the samples by stamp."""
    order = np.argsort(samples.stamps, kind="stable")
    k = training_count(len(samples), validation_fraction)
    return samples.select(order[:k]), samples.select(order[k:])


def design(z: FloatArray, centres: FloatArray, widths: FloatArray) -> FloatArray:
    """Hidden activations (n, H) for positions z (n,), centres and widths (H,), same units."""
    d = (z[:, None] - centres[None, :]) / widths[None, :]
    return np.exp(-0.5 * d * d)


def normal_equations(hidden: FloatArray, stats: RangeStats) -> tuple[FloatArray, FloatArray]:
    """Per-cell masked least-squares normal equations of the output weights.

    Per cell ``i``: ``A_i = Σ_u N_ui h_u h_uᵀ`` and ``b_i = Σ_u h_u (K_ui − 0.5 N_ui)``.

    Args:
        hidden: (U, H) activations at the statistics' positions.
        stats: the training statistics.

    Returns:
        ``(A, b)``: (C, H, H) and (C, H).
    """
    n_hidden = hidden.shape[1]
    iu, ju = np.triu_indices(n_hidden)
    gram_upper = stats.counts.T @ (hidden[:, iu] * hidden[:, ju])  # (C, T)
    gram = np.empty((gram_upper.shape[0], n_hidden, n_hidden))
    gram[:, iu, ju] = gram_upper
    gram[:, ju, iu] = gram_upper
    rhs = (hidden.T @ (stats.sums - BIAS * stats.counts)).T  # (C, H)
    return gram, rhs


def solve_ridge(gram: FloatArray, rhs: FloatArray, ridge: float) -> FloatArray:
    """(H, C) weights minimising the summed squared error plus ``ridge·‖w‖²``, all cells at once."""
    regularised = gram + ridge * np.eye(gram.shape[1])
    return np.asarray(np.linalg.solve(regularised, rhs[:, :, None])[:, :, 0].T, dtype=np.float64)


def validation_loss(z: FloatArray, stats: RangeStats, params: tuple[FloatArray, ...]) -> float:
    """Masked mean squared error of the clipped outputs (the Brier score) on statistics at z."""
    centres, widths, weights = params
    outputs = np.clip(BIAS + design(z, centres, widths) @ weights, 0.0, 1.0)
    return stats.sse(outputs) / max(stats.n_labels, 1)


class RBFNetwork:
    """The paper's RBF network; hyper-parameters in the constructor, learned state in ``*_``.

    Args:
        hidden: number of Gaussian hidden units (≥ 4: two of them sit at ``±inf``).
        optimizer: ``"fast"`` (variable projection, default) or ``"delta"`` (the paper's rule).
        learn_centres: also learn the centres (default: fixed, evenly spread).
        learning_rate: delta-rule step γ in ``Δw = 2γ (t − o) ∂o/∂w`` (input in centre spacings).
        epochs: most width steps (fast) or passes over the samples (delta); default 200 / 40.
        ridge: penalty ``ridge·‖W‖²`` on the summed squared error. fast: ``None`` chooses it on
            the validation part from :data:`RIDGE_GRID` (:data:`DEFAULT_RIDGE` without one);
            delta: ``None`` is the paper's rule (no penalty), a number adds the weight decay.
        validation_fraction: the last fraction of the samples, in time order, kept for validation.
        patience: steps without a lower validation loss before stopping; default 5 / 3.
        seed: seeds the delta rule's sample order.

    Learned attributes (after :meth:`fit`): ``axis_`` (:class:`~sonarcal.rangestats.InputAxis`),
    ``grid_``, ``centres_`` and ``widths_`` (H,) metres, ``weights_`` (H, cells, cells),
    ``ridge_`` (the penalty used), ``history_`` (lists ``step``, ``train_loss`` (mean squared
    error), ``validation_loss`` (Brier of the clipped outputs), ``seconds`` since ``fit()``
    started), ``n_train_``, ``n_validation_``. The parameters kept are those of the step with the
    lowest validation loss.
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
        if ridge is not None and not (np.isfinite(ridge) and ridge >= 0):
            raise InputError(f"ridge must be >= 0, got {ridge!r}")
        self.hidden = hidden
        self.optimizer: Optimizer = optimizer
        self.learn_centres = learn_centres
        self.learning_rate = float(learning_rate)
        self.epochs = int(_DEFAULTS[optimizer]["epochs"] if epochs is None else epochs)
        self.ridge = None if ridge is None else float(ridge)
        self.validation_fraction = float(validation_fraction)
        self.patience = int(_DEFAULTS[optimizer]["patience"] if patience is None else patience)
        self.seed = int(seed)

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
        axis = InputAxis(sensor.min_range, sensor.max_range, self.hidden)
        n_train = training_count(n, self.validation_fraction)
        if n_train < 1 or not mask[:n_train].any():
            raise InputError(
                "the training part of the samples has no labelled cells; nothing to learn"
            )
        train_part, val_part = slice(0, n_train), slice(n_train, n)
        train = make_stats(axis, ranges[train_part], train_part)
        val = make_stats(axis, ranges[val_part], val_part) if n_train < n else None
        if val is not None and val.n_labels == 0:
            val = None
        z_centres = np.arange(self.hidden, dtype=np.float64)
        z_widths = np.full(self.hidden, 0.5)
        if self.optimizer == "fast":
            params, history, self.ridge_ = _fit_fast(
                train, val, (z_centres, z_widths), self, start=start, progress=progress
            )
        else:
            data = sparse_samples(
                axis, ranges[train_part], mask[train_part], dense_targets[train_part]
            )
            params, history = _fit_delta(
                data, train, val, (z_centres, z_widths), self, start=start, progress=progress
            )
            self.ridge_ = self.ridge or 0.0
        self._set(axis, grid, params)
        self.history_ = history
        self.n_train_ = n_train
        self.n_validation_ = n - n_train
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


# ---------------------------------------------------------------------- fast


class ReducedObjective:
    """The variable-projection objective: weights solved exactly, gradient in the widths."""

    def __init__(self, stats: RangeStats, centres: FloatArray, learn_centres: bool) -> None:
        self.stats = stats
        self.z = (stats.positions - stats.axis.low) / stats.axis.spacing
        self.centres = centres
        self.learn_centres = learn_centres
        self.max_width = max_width(centres.shape[0])
        self.ridge = DEFAULT_RIDGE
        self.scale = 1.0 / max(stats.n_labels, 1)

    # widths = MIN + e·M / (e + M), e = exp(θ), M = max − MIN: ≈ exp(θ) for small widths, a
    # smooth cap at the longest width (the whole input axis) for large ones

    def pack(self, centres: FloatArray, widths: FloatArray) -> FloatArray:
        span = self.max_width - _MIN_WIDTH
        above = np.clip(widths - _MIN_WIDTH, 1e-12, span * (1.0 - 1e-12))
        theta = np.log(above * span / (span - above))
        return np.concatenate([theta, centres]) if self.learn_centres else theta

    def unpack(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        h = self.centres.shape[0]
        span = self.max_width - _MIN_WIDTH
        e = np.exp(np.minimum(theta[:h], 700.0))
        widths = _MIN_WIDTH + e * span / (e + span)
        centres = theta[h:] if self.learn_centres else self.centres
        return centres, widths

    def width_slope(self, theta: FloatArray) -> FloatArray:
        """d widths / d θ."""
        span = self.max_width - _MIN_WIDTH
        e = np.exp(np.minimum(theta[: self.centres.shape[0]], 700.0))
        return e * span**2 / (e + span) ** 2

    def data_loss(self, value: float, weights: FloatArray) -> float:
        """The mean squared error alone: ``value`` without its ridge term."""
        return value - self.ridge * float(np.sum(weights * weights)) * self.scale

    def prepare(self, theta: FloatArray) -> _Prepared:
        """Activations and normal equations at theta (the costly part, independent of the ridge)."""
        centres, widths = self.unpack(theta)
        hidden = design(self.z, centres, widths)
        return _Prepared(theta, centres, widths, hidden, *normal_equations(hidden, self.stats))

    def finish(self, prep: _Prepared, ridge: float) -> tuple[float, FloatArray, FloatArray]:
        """(objective per label, gradient, weights (H, C)) from prepared equations.

        The objective is the mean squared error plus ``ridge·‖W‖² / n_labels`` at the exact
        weights; by the envelope theorem its gradient is the partial gradient at those weights.
        """
        weights = solve_ridge(prep.gram, prep.rhs, ridge)
        outputs = BIAS + prep.hidden @ weights
        value = self.stats.sse(outputs) + ridge * float(np.sum(weights * weights))
        d_out = 2.0 * (outputs * self.stats.counts - self.stats.sums)  # (U, C)
        d_hidden = (d_out @ weights.T) * prep.hidden  # (U, H)
        offset = self.z[:, None] - prep.centres[None, :]
        slope = self.width_slope(prep.theta)
        grad = [np.sum(d_hidden * offset**2, axis=0) / prep.widths**3 * slope]
        if self.learn_centres:
            grad.append(np.sum(d_hidden * offset, axis=0) / prep.widths**2)
        return value * self.scale, np.concatenate(grad) * self.scale, weights

    def __call__(self, theta: FloatArray) -> tuple[float, FloatArray, FloatArray]:
        """(objective per label, gradient, weights (H, C)) at theta = [θ widths, centres?]."""
        return self.finish(self.prepare(theta), self.ridge)


@dataclass(frozen=True)
class _Prepared:
    theta: FloatArray
    centres: FloatArray
    widths: FloatArray
    hidden: FloatArray  # (U, H)
    gram: FloatArray  # (C, H, H)
    rhs: FloatArray  # (C, H)


def _best_ridge(prep: _Prepared, candidates: FloatArray, tracker: _Tracker) -> tuple[float, float]:
    """(ridge, validation loss) of the candidate with the lowest validation loss."""
    best = (0.0, np.inf)
    for ridge in candidates:
        weights = solve_ridge(prep.gram, prep.rhs, float(ridge))
        loss = tracker.validation_loss((prep.centres, prep.widths, weights))
        if loss < best[1]:
            best = (float(ridge), loss)
    return best


def _fit_fast(
    train: RangeStats,
    val: RangeStats | None,
    init: tuple[FloatArray, FloatArray],
    net: RBFNetwork,
    *,
    start: float,
    progress: ProgressFn,
) -> tuple[tuple[FloatArray, ...], dict[str, list[float]], float]:
    """BFGS on the widths with exact weights; the ridge follows the widths on validation.

    With ``ridge=None`` and a validation part, the ridge starts as the best of
    :data:`RIDGE_GRID` at the initial widths; after every step its two neighbours on the grid
    are tried on the validation part and the best of the three is kept (BFGS restarts when it
    changes, since the objective did).
    """
    objective = ReducedObjective(train, init[0], net.learn_centres)
    tracker = _Tracker(val, net.patience, net.epochs, start, progress)
    auto = net.ridge is None and val is not None
    theta = objective.pack(*init)
    prep = objective.prepare(theta)
    if auto:
        objective.ridge = _best_ridge(prep, RIDGE_GRID, tracker)[0]
    else:
        objective.ridge = DEFAULT_RIDGE if net.ridge is None else net.ridge
    value, grad, weights = objective.finish(prep, objective.ridge)
    tracker.record(
        0,
        objective.data_loss(value, weights),
        (prep.centres, prep.widths, weights),
        tag=objective.ridge,
    )
    inverse: FloatArray | None = None
    for step in range(1, net.epochs + 1):
        direction = -grad if inverse is None else -(inverse @ grad)
        if float(grad @ direction) >= 0.0:
            inverse, direction = None, -grad
        # at most 0.5 (a steepest-descent step) or 1.0 in any θ per step
        limit = 0.5 if inverse is None else 1.0
        direction = direction * min(1.0, limit / max(float(np.max(np.abs(direction))), 1e-300))
        slope = float(grad @ direction)
        t, accepted = 1.0, False
        for _ in range(30):
            prep = objective.prepare(theta + t * direction)
            new_value, new_grad, new_weights = objective.finish(prep, objective.ridge)
            if new_value <= value + 1e-4 * t * slope:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            break
        s, y = t * direction, new_grad - grad
        sy = float(s @ y)
        if sy > 1e-12 * float(np.linalg.norm(s) * np.linalg.norm(y)):
            if inverse is None:
                inverse = np.eye(theta.shape[0]) * (sy / float(y @ y))
            rho = 1.0 / sy
            left = np.eye(theta.shape[0]) - rho * np.outer(s, y)
            inverse = left @ inverse @ left.T + rho * np.outer(s, s)
        theta, grad, weights = theta + s, new_grad, new_weights
        improvement, value = value - new_value, new_value
        loss = None
        if auto:
            k = int(np.argmin(np.abs(np.log(RIDGE_GRID / objective.ridge))))
            ridge, loss = _best_ridge(prep, RIDGE_GRID[max(k - 1, 0) : k + 2], tracker)
            if ridge != objective.ridge:
                objective.ridge = ridge
                value, grad, weights = objective.finish(prep, ridge)
                inverse, improvement = None, np.inf
        train_loss = objective.data_loss(value, weights)
        params = (prep.centres, prep.widths, weights)
        if tracker.record(step, train_loss, params, tag=objective.ridge, validation=loss):
            break
        if improvement <= 1e-12 * abs(value):
            break
    return tracker.best(), tracker.history, tracker.best_tag


class _Tracker:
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


# --------------------------------------------------------------------- delta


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

        ``decay`` is the per-sample weight decay ``2γλ/n`` of a ridge ``λ`` spread over n
        samples; it (and the width floor) is applied once per block of :data:`_BLOCK` samples,
        where the per-sample factor is within 1e-3 of 1 the difference is below 1e-6.
        """
        z, indptr = data.z.tolist(), data.indptr.tolist()
        cells, targets = data.cells, data.targets
        centres, widths, weights_t = self.centres, self.widths, self.weights_t
        step = 2.0 * rate
        todo = order.tolist()
        for first in range(0, len(todo), _BLOCK):
            for n in todo[first : first + _BLOCK]:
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
                weights_t *= (1.0 - decay) ** min(_BLOCK, len(todo) - first)
            np.clip(widths, _MIN_WIDTH, max_width(widths.shape[0]), out=widths)


def _fit_delta(
    data: SparseSamples,
    train: RangeStats,
    val: RangeStats | None,
    init: tuple[FloatArray, FloatArray],
    net: RBFNetwork,
    *,
    start: float,
    progress: ProgressFn,
) -> tuple[tuple[FloatArray, ...], dict[str, list[float]]]:
    rng = np.random.default_rng(net.seed)
    n_cells = train.counts.shape[1]
    state = DeltaState(init[0].copy(), init[1].copy(), np.zeros((n_cells, net.hidden)))
    train_z = (train.positions - train.axis.low) / train.axis.spacing
    tracker = _Tracker(val, net.patience, net.epochs, start, progress)

    def train_loss() -> float:
        out = BIAS + design(train_z, state.centres, state.widths) @ state.weights_t.T
        return train.sse(out) / max(train.n_labels, 1)

    tracker.record(0, train_loss(), state.params())
    rate = net.learning_rate
    for epoch in range(1, net.epochs + 1):
        order = rng.permutation(data.z.shape[0])
        decay = 2.0 * rate * (net.ridge or 0.0) / max(data.z.shape[0], 1)
        state.epoch(data, order, rate, net.learn_centres, decay=decay)
        if tracker.record(epoch, train_loss(), state.params()):
            break
        if tracker.since_best:  # no better validation loss this epoch: halve the step
            rate *= 0.5
    return tracker.best(), tracker.history
