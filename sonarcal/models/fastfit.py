"""The ``fast`` optimiser: variable projection with exact ridge least squares for the weights.

For given widths (and centres) the output weights minimising the masked squared error plus
``ridge·‖W‖²`` are solved exactly, cell by cell, from the normal equations built on the
sufficient statistics; the widths follow BFGS with an Armijo line search on that reduced
objective. See docs/models.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.progress import ProgressFn
from .rangestats import RangeStats
from .rbf import BIAS, MIN_WIDTH, FitSettings, Tracker, design, max_width

FloatArray = NDArray[np.float64]

DEFAULT_RIDGE = 10.0
RIDGE_GRID = 10.0 ** np.arange(-2.0, 4.01, 0.5)  # candidates for the validation-chosen ridge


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
        span = self.max_width - MIN_WIDTH
        above = np.clip(widths - MIN_WIDTH, 1e-12, span * (1.0 - 1e-12))
        theta = np.log(above * span / (span - above))
        return np.concatenate([theta, centres]) if self.learn_centres else theta

    def unpack(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        h = self.centres.shape[0]
        span = self.max_width - MIN_WIDTH
        e = np.exp(np.minimum(theta[:h], 700.0))
        widths = MIN_WIDTH + e * span / (e + span)
        centres = theta[h:] if self.learn_centres else self.centres
        return centres, widths

    def width_slope(self, theta: FloatArray) -> FloatArray:
        """d widths / d θ."""
        span = self.max_width - MIN_WIDTH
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

    def finish(
        self, prep: _Prepared, ridge: float, weights: FloatArray | None = None
    ) -> tuple[float, FloatArray, FloatArray]:
        """(objective per label, gradient, weights (H, C)) from prepared equations.

        The objective is the mean squared error plus ``ridge·‖W‖² / n_labels`` at the exact
        weights (``weights``: already solved at ``ridge``); by the envelope theorem its gradient
        is the partial gradient at those weights.
        """
        if weights is None:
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


def _best_ridge(
    prep: _Prepared,
    candidates: FloatArray,
    tracker: Tracker,
    known: tuple[float, FloatArray] | None = None,
) -> tuple[float, float, FloatArray | None]:
    """(ridge, validation loss, weights) of the candidate with the lowest validation loss (no
    weights if none has a finite loss); ``known``: (ridge, weights) already solved on ``prep``."""
    best: tuple[float, float, FloatArray | None] = (0.0, np.inf, None)
    for ridge in candidates:
        if known is not None and ridge == known[0]:
            weights = known[1]
        else:
            weights = solve_ridge(prep.gram, prep.rhs, float(ridge))
        loss = tracker.validation_loss((prep.centres, prep.widths, weights))
        if loss < best[1]:
            best = (float(ridge), loss, weights)
    return best


def _line_search(
    objective: ReducedObjective,
    theta: FloatArray,
    direction: FloatArray,
    value: float,
    slope: float,
) -> tuple[float, _Prepared, tuple[float, FloatArray, FloatArray]] | None:
    """Backtracking from a full step, halving up to 30 times, to the first step ``t`` meeting
    Armijo's condition: ``(t, prepared equations, (value, gradient, weights))``, or None."""
    t = 1.0
    for _ in range(30):
        prep = objective.prepare(theta + t * direction)
        found = objective.finish(prep, objective.ridge)
        if found[0] <= value + 1e-4 * t * slope:
            return t, prep, found
        t *= 0.5
    return None


def _step_direction(
    grad: FloatArray, inverse: FloatArray | None
) -> tuple[FloatArray, FloatArray | None]:
    """The quasi-Newton direction and the inverse Hessian kept: steepest descent when there is
    none or its direction does not descend; at most 0.5 (a steepest-descent step) or 1.0 in
    any θ."""
    direction = -grad if inverse is None else -(inverse @ grad)
    if float(grad @ direction) >= 0.0:
        inverse, direction = None, -grad
    limit = 0.5 if inverse is None else 1.0
    return direction * min(1.0, limit / max(float(np.max(np.abs(direction))), 1e-300)), inverse


def _neighbours(ridge: float) -> FloatArray:
    """``ridge``'s place on :data:`RIDGE_GRID` and its neighbours there."""
    k = int(np.argmin(np.abs(np.log(RIDGE_GRID / ridge))))
    return RIDGE_GRID[max(k - 1, 0) : k + 2]


def _bfgs_update(inverse: FloatArray | None, s: FloatArray, y: FloatArray) -> FloatArray | None:
    """The BFGS inverse Hessian after step ``s`` changed the gradient by ``y`` (started scaled
    from the identity; kept as it is when the curvature ``s·y`` is not positive)."""
    sy = float(s @ y)
    if sy <= 1e-12 * float(np.linalg.norm(s) * np.linalg.norm(y)):
        return inverse
    if inverse is None:
        inverse = np.eye(s.shape[0]) * (sy / float(y @ y))
    rho = 1.0 / sy
    left = np.eye(s.shape[0]) - rho * np.outer(s, y)
    return np.asarray(left @ inverse @ left.T + rho * np.outer(s, s))


def fit_fast(
    train: RangeStats,
    val: RangeStats | None,
    init: tuple[FloatArray, FloatArray],
    settings: FitSettings,
    *,
    start: float,
    progress: ProgressFn,
) -> tuple[tuple[FloatArray, ...], dict[str, list[float]], float]:
    """BFGS on the widths with exact weights; the ridge follows the widths on validation.

    With ``ridge=None`` and a validation part, the ridge starts as the best of
    :data:`RIDGE_GRID` at the initial widths; after every step its two neighbours on the grid
    are tried on the validation part and the best of the three is kept (BFGS restarts when it
    changes, since the objective did).

    Args:
        train: training statistics; val: validation statistics or None.
        init: (centres, widths) (H,) in centre spacings.
        settings: epochs, patience, learn_centres and ridge (None: chosen as above).
        start: ``time.perf_counter()`` when fitting began; progress: called every step.

    Returns:
        ``((centres, widths, weights (H, C)), history, ridge)`` of the best validation step.
    """
    objective = ReducedObjective(train, init[0], settings.learn_centres)
    tracker = Tracker(val, settings.patience, settings.epochs, start, progress)
    auto = settings.ridge is None and val is not None
    theta = objective.pack(*init)
    prep = objective.prepare(theta)
    solved = None
    if auto:
        objective.ridge, _, solved = _best_ridge(prep, RIDGE_GRID, tracker)
    else:
        objective.ridge = DEFAULT_RIDGE if settings.ridge is None else settings.ridge
    value, grad, weights = objective.finish(prep, objective.ridge, solved)
    tracker.record(
        0,
        objective.data_loss(value, weights),
        (prep.centres, prep.widths, weights),
        tag=objective.ridge,
    )
    inverse: FloatArray | None = None
    for step in range(1, settings.epochs + 1):
        direction, inverse = _step_direction(grad, inverse)
        found = _line_search(objective, theta, direction, value, float(grad @ direction))
        if found is None:
            break
        t, prep, (new_value, new_grad, new_weights) = found
        s = t * direction
        inverse = _bfgs_update(inverse, s, new_grad - grad)
        theta, grad, weights = theta + s, new_grad, new_weights
        improvement, value = value - new_value, new_value
        loss = None
        if auto:
            known = (objective.ridge, new_weights)
            ridge, loss, solved = _best_ridge(prep, _neighbours(objective.ridge), tracker, known)
            if ridge != objective.ridge:
                objective.ridge = ridge
                value, grad, weights = objective.finish(prep, ridge, solved)
                inverse, improvement = None, np.inf
        train_loss = objective.data_loss(value, weights)
        params = (prep.centres, prep.widths, weights)
        if tracker.record(step, train_loss, params, tag=objective.ridge, validation=loss):
            break
        if improvement <= 1e-12 * abs(value):
            break
    return tracker.best(), tracker.history, tracker.best_tag
