"""Baselines the network is judged against, with the same fit/predict contract.

* :class:`GaussianModel`: an Elfes-style sensor model turned into ``P(occupied | s)`` by Bayes'
  rule (paper eqs. 3.2–3.3) with each cell's base rate as its prior, its four shape parameters
  (range σ₀, σ₁, beam width, detection) fitted by Nelder–Mead on the same masked squared error as
  the network: a cone that says the base rate wherever the beam does not reach.
* :class:`HistogramModel`: per-range-bin label frequencies of the training samples.
* :class:`BaseRateModel`: per-cell label frequencies of the training samples, ignoring the reading.
* :class:`PriorModel`: 0.5 everywhere.

The equations are in ``docs/models.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import astuple, dataclass
from typing import Self

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid
from ..core.progress import ProgressFn, no_progress
from ..core.samples import Samples, SensorLimits
from ..errors import InputError
from .rangestats import InputAxis, RangeStats, stats_from_labels

FloatArray = NDArray[np.float64]

PRIOR = 0.5
_GAUSSIAN_GROUPS = 200  # finite range groups the Gaussian model is fitted on
_MAX_BEAM = 2.0 * math.pi  # rad: the angular factor's standard deviation stays below this


def _training_stats(samples: Samples) -> RangeStats:
    if samples.n_labels == 0:
        raise InputError("the samples hold no labelled cells; nothing to fit")
    axis = InputAxis(samples.sensor.min_range, samples.sensor.max_range)
    return stats_from_labels(axis, samples.ranges, samples.labels)


def _readings(ranges: NDArray[np.floating]) -> FloatArray:
    s = np.asarray(ranges, dtype=np.float64)
    if s.ndim != 1 or np.isnan(s).any():
        raise InputError("ranges must be a 1-D array without NaN")
    return s


def _not_fitted(name: str) -> InputError:
    return InputError(f"this {name} is not fitted yet; call fit() first")


def shrunk_frequency(hits: FloatArray, labelled: FloatArray) -> FloatArray:
    """``(hits + 0.5) / (labelled + 1)``: a label frequency shrunk by one pseudo-label to 0.5."""
    return (hits + 0.5) / (labelled + 1.0)


def base_rates(stats: RangeStats, grid: Grid) -> FloatArray:
    """(cells, cells) each cell's shrunk hit frequency over every training reading."""
    hits = stats.sums.sum(axis=0)
    labelled = stats.counts.sum(axis=0)
    return shrunk_frequency(hits, labelled).reshape(grid.cells, grid.cells)


# --------------------------------------------------------------------- Gaussian


def normal_sf(z: FloatArray) -> FloatArray:
    """Upper tail ``1 − Φ(z)`` of the standard normal (Abramowitz–Stegun 7.1.26, error < 1e-7)."""
    x = np.abs(z) / math.sqrt(2.0)
    t = 1.0 / (1.0 + 0.3275911 * x)
    poly = t * (
        0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429)))
    )
    half_erfc = 0.5 * poly * np.exp(-x * x)  # = 1 − Φ(|z|)
    return np.where(z >= 0, half_erfc, 1.0 - half_erfc)


@dataclass(frozen=True)
class GaussianParameters:
    """The Gaussian sensor model's parameters (metres, radians, probabilities).

    Attributes:
        sigma0: range standard deviation of an echo from a cell at distance 0.
        sigma1: growth of that standard deviation per metre of distance.
        beam: standard deviation of the angular factor about the boresight.
        detection: probability that an occupied cell on the boresight returns its echo.
        p_no_echo: how often the background gives no echo (``+inf``), counted.
        p_too_close: how often the background gives ``-inf``, counted.
    """

    sigma0: float
    sigma1: float
    beam: float
    detection: float
    p_no_echo: float
    p_too_close: float

    def to_json(self) -> dict[str, float]:
        return dict(zip(_PARAMETER_NAMES, astuple(self), strict=True))


_PARAMETER_NAMES = ("sigma0", "sigma1", "beam", "detection", "p_no_echo", "p_too_close")


def gaussian_probability(
    ranges: FloatArray,
    grid: Grid,
    sensor: SensorLimits,
    params: GaussianParameters,
    prior: FloatArray | float = PRIOR,
) -> FloatArray:
    """``P(c occupied | s) = L π / (L π + 1 − π)``: eqs. 3.2–3.3, ``L`` the likelihood ratio.

    ``L = p(s | occ) / p(s | empty)`` with ``p(s | empty) = b(s)`` (the background density) and
    ``p(s | occ) = (1 − a) b(s) + a [b(s) (1 − Φ(z)) + φ(z) / σ · S_b(s)]``, ``z = (s − r) / σ``:
    the first echo of the background and of the cell's own echo at ``r`` (see docs/models.md).

    Args:
        ranges: (n,) metres, ``±inf`` allowed; finite values are clipped onto the sensor limits.
        grid: the sensor grid.
        sensor: the limits (``max_range`` bounds what the beam can see).
        params: the model's parameters.
        prior: ``π = P(c occupied)`` before the reading, a number or (cells, cells); where the
            beam does not reach (``L = 1``) the result is the prior.

    Returns:
        (n, cells, cells) float64.
    """
    centres = grid.cell_centres().reshape(-1, 2)
    r = np.hypot(centres[:, 0], centres[:, 1])  # (C,)
    alpha = np.arctan2(centres[:, 1], centres[:, 0])
    seen = params.detection * np.exp(-0.5 * (alpha / params.beam) ** 2) * (r <= sensor.max_range)
    sigma = params.sigma0 + params.sigma1 * r
    s = np.asarray(ranges, dtype=np.float64)
    finite = np.isfinite(s)
    s_f = np.clip(np.where(finite, s, sensor.max_range), sensor.min_range, sensor.max_range)
    p_finite = max(1.0 - params.p_no_echo - params.p_too_close, 1e-9)
    span = sensor.max_range - sensor.min_range
    inverse_hazard = (sensor.max_range - s_f) + params.p_no_echo * span / p_finite  # S_b / b, m
    z = (s_f[:, None] - r[None, :]) / sigma[None, :]
    density = np.exp(-0.5 * z * z) / (math.sqrt(2.0 * math.pi) * sigma[None, :])
    echo = normal_sf(z) + density * inverse_hazard[:, None]
    ratio = 1.0 - seen + seen * echo
    too_close = 1.0 - seen + seen / max(params.p_too_close, 1e-9)
    ratio = np.where(
        finite[:, None],
        ratio,
        np.where(
            (s > 0)[:, None],
            (1.0 - seen)[None, :],
            np.where(r < sensor.min_range, too_close, 1.0)[None, :],
        ),
    )
    pi = np.broadcast_to(np.asarray(prior, dtype=np.float64), (grid.cells, grid.cells))
    pi = pi.reshape(1, -1)
    out = ratio * pi / (ratio * pi + 1.0 - pi)
    return out.reshape(s.shape[0], grid.cells, grid.cells)


def nelder_mead(
    f: Callable[[FloatArray], float],
    x0: FloatArray,
    *,
    step: float = 0.5,
    max_evals: int = 400,
    tol: float = 1e-7,
) -> tuple[FloatArray, float]:
    """Minimise ``f`` from ``x0`` (standard coefficients 1, 2, ½, ½); returns (x, f(x)).

    Stops after ``max_evals`` evaluations or when the simplex' values differ by < ``tol``.
    """
    dim = x0.shape[0]
    simplex = np.vstack([x0, x0 + step * np.eye(dim)])
    values = np.array([f(x) for x in simplex])
    evals = dim + 1
    while evals < max_evals:
        order = np.argsort(values, kind="stable")
        simplex, values = simplex[order], values[order]
        if values[-1] - values[0] < tol * (abs(values[0]) + tol):
            break
        centroid = simplex[:-1].mean(axis=0)
        reflected = centroid + (centroid - simplex[-1])
        f_r = f(reflected)
        evals += 1
        if f_r < values[0]:
            expanded = centroid + 2.0 * (centroid - simplex[-1])
            f_e = f(expanded)
            evals += 1
            simplex[-1], values[-1] = (expanded, f_e) if f_e < f_r else (reflected, f_r)
        elif f_r < values[-2]:
            simplex[-1], values[-1] = reflected, f_r
        else:
            inside = f_r >= values[-1]
            target = simplex[-1] if inside else reflected
            contracted = centroid + 0.5 * (target - centroid)
            f_c = f(contracted)
            evals += 1
            if f_c < min(f_r, values[-1]):
                simplex[-1], values[-1] = contracted, f_c
            else:  # shrink towards the best vertex
                simplex[1:] = simplex[0] + 0.5 * (simplex[1:] - simplex[0])
                values[1:] = [f(x) for x in simplex[1:]]
                evals += dim
    best = int(np.argmin(values))
    return simplex[best], float(values[best])


class GaussianModel:
    """Elfes-style Gaussian sensor model through Bayes' rule (eqs. 3.2–3.3), fitted on the SSE.

    The prior of each cell is its base rate on the training samples (:func:`base_rates`), so
    outside the beam the model says what is known without the reading; with a prior of 0.5 there
    instead, off-beam free labels would pay 0.25 each and the fit would widen the beam to a
    360° ring to make them lean free.
    """

    def fit(self, samples: Samples, *, progress: ProgressFn = no_progress) -> Self:
        return self.fit_stats(_training_stats(samples), samples.grid, samples.sensor)

    def fit_stats(self, stats: RangeStats, grid: Grid, sensor: SensorLimits) -> Self:
        """Fit on training statistics (any input axis over the same sensor limits)."""
        axis = stats.axis
        total = max(int(stats.samples.sum()), 1)
        p_inf = (int(stats.samples[stats.positions >= axis.high].sum()) + 1) / (total + 2)
        p_ninf = (int(stats.samples[stats.positions <= axis.low].sum()) + 1) / (total + 2)
        coarse = stats.coarsened(
            max(axis.step, (axis.max_range - axis.min_range) / _GAUSSIAN_GROUPS)
        )
        ranges = axis.ranges_of(coarse.positions)
        scale = 1.0 / max(coarse.n_labels, 1)
        prior = base_rates(stats, grid)

        floor = grid.resolution / math.sqrt(12.0)  # an echo comes from anywhere in the cell

        def params_of(u: FloatArray) -> GaussianParameters:
            return GaussianParameters(
                floor + float(np.exp(u[0])),
                float(np.exp(u[1])),
                float(_MAX_BEAM / (1.0 + np.exp(-u[2]))),
                float(1.0 / (1.0 + np.exp(-u[3]))),
                p_inf,
                p_ninf,
            )

        def loss(u: FloatArray) -> float:
            probs = gaussian_probability(ranges, grid, sensor, params_of(u), prior)
            return coarse.sse(probs.reshape(ranges.shape[0], -1)) * scale

        fov = sensor.field_of_view
        beam = min(fov / 2.0, 0.9 * _MAX_BEAM) if np.isfinite(fov) else 0.25
        x0 = np.array(
            [
                math.log(floor / 2.0),
                math.log(0.02),
                -math.log(_MAX_BEAM / beam - 1.0),
                math.log(9.0),
            ]
        )  # sigma0 = 1.5 floor, sigma1 = 0.02, beam from the field of view, detection 0.9
        best, value = nelder_mead(loss, x0)
        self.params_ = params_of(best)
        self.train_loss_ = value
        self.grid_ = grid
        self.sensor_ = sensor
        self.prior_ = prior
        return self

    @classmethod
    def from_parameters(
        cls,
        params: GaussianParameters,
        grid: Grid,
        sensor: SensorLimits,
        prior: FloatArray | None = None,
    ) -> GaussianModel:
        """A fitted model from its parameters; ``prior`` (cells, cells), default 0.5 everywhere."""
        pi = np.full((grid.cells, grid.cells), PRIOR) if prior is None else prior
        if pi.shape != (grid.cells, grid.cells) or not np.all((pi > 0) & (pi < 1)):
            raise InputError("the gaussian prior must be (cells, cells) probabilities in (0, 1)")
        model = cls()
        model.params_, model.grid_, model.sensor_, model.prior_ = params, grid, sensor, pi
        return model

    def parameter_array(self) -> FloatArray:
        """(6,) the parameters in :class:`GaussianParameters` order."""
        return np.array(astuple(self.params_), dtype=np.float64)

    @staticmethod
    def parameters_from_array(values: FloatArray) -> GaussianParameters:
        if values.shape != (len(_PARAMETER_NAMES),) or not np.all(np.isfinite(values)):
            raise InputError(f"gaussian parameters must be {len(_PARAMETER_NAMES)} finite numbers")
        return GaussianParameters(*(float(v) for v in values))

    def predict(self, ranges: NDArray[np.floating]) -> FloatArray:
        """(n, cells, cells) ``P(occupied | s)`` for ranges (n,) metres."""
        if not hasattr(self, "params_"):
            raise _not_fitted("GaussianModel")
        return gaussian_probability(
            _readings(ranges), self.grid_, self.sensor_, self.params_, self.prior_
        )


# -------------------------------------------------------------------- histogram


class HistogramModel:
    """Per-range-bin hit frequency among labelled cells.

    Bins: equal-count bins of the finite training readings, as many as give every bin at least
    ``min_count`` readings (at most ``max_bins``, at least one), with edges half-way between
    adjacent distinct readings; ``-inf`` and ``+inf`` each have their own bin. In each bin and cell
    the probability is ``(hits + 0.5) / (labelled + 1)``: the frequency, shrunk by one
    pseudo-label towards 0.5, so a cell never labelled in a bin gets 0.5.
    """

    def __init__(self, *, min_count: int = 200, max_bins: int = 32) -> None:
        if min_count < 1 or max_bins < 1:
            raise InputError("histogram min_count and max_bins must be >= 1")
        self.min_count = min_count
        self.max_bins = max_bins

    def fit(self, samples: Samples, *, progress: ProgressFn = no_progress) -> Self:
        return self.fit_stats(_training_stats(samples), samples.grid, samples.sensor)

    def fit_stats(self, stats: RangeStats, grid: Grid, sensor: SensorLimits) -> Self:
        axis = stats.axis
        finite = (stats.positions > axis.low) & (stats.positions < axis.high)
        x = stats.positions[finite]
        weights = stats.samples[finite]
        n_bins = int(np.clip(weights.sum() // self.min_count, 1, self.max_bins))
        inner = np.empty(0)
        if n_bins > 1 and x.shape[0] > 1:
            cumulative = np.cumsum(weights)
            cut = np.searchsorted(cumulative, cumulative[-1] * np.arange(1, n_bins) / n_bins)
            cut = np.unique(np.clip(cut, 0, x.shape[0] - 2))
            inner = 0.5 * (x[cut] + x[cut + 1])
        self.edges_ = np.concatenate([[sensor.min_range], inner, [sensor.max_range]])
        self.grid_ = grid
        self.sensor_ = sensor
        group_bin = self._bins(axis.ranges_of(stats.positions))
        n_total = self.edges_.shape[0] + 1  # finite bins, then -inf, then +inf
        counts = np.zeros((n_total, stats.counts.shape[1]))
        hits = np.zeros_like(counts)
        np.add.at(counts, group_bin, stats.counts)
        np.add.at(hits, group_bin, stats.sums)
        self.probabilities_ = shrunk_frequency(hits, counts).reshape(
            n_total, grid.cells, grid.cells
        )
        self.bin_labels_ = counts.sum(axis=1)
        return self

    @classmethod
    def from_parameters(
        cls, edges: FloatArray, probabilities: FloatArray, grid: Grid, sensor: SensorLimits
    ) -> HistogramModel:
        n_finite = edges.shape[0] - 1
        if (
            edges.ndim != 1
            or n_finite < 1
            or probabilities.shape != (n_finite + 2, grid.cells, grid.cells)
            or np.any(np.diff(edges) <= 0)
            or not np.all((probabilities >= 0) & (probabilities <= 1))
        ):
            raise InputError("histogram arrays are malformed (edges, probabilities shape or range)")
        model = cls()
        model.edges_, model.probabilities_ = edges, probabilities
        model.grid_, model.sensor_ = grid, sensor
        return model

    def _bins(self, ranges: FloatArray) -> NDArray[np.intp]:
        n_finite = self.edges_.shape[0] - 1
        finite_bin = np.searchsorted(
            self.edges_[1:-1], np.where(np.isfinite(ranges), ranges, 0.0), side="right"
        )
        return np.where(
            np.isfinite(ranges), finite_bin, np.where(ranges > 0, n_finite + 1, n_finite)
        )

    def predict(self, ranges: NDArray[np.floating]) -> FloatArray:
        """(n, cells, cells) bin frequencies for ranges (n,) metres."""
        if not hasattr(self, "probabilities_"):
            raise _not_fitted("HistogramModel")
        return self.probabilities_[self._bins(_readings(ranges))]


# -------------------------------------------------------------------- base rate


class BaseRateModel:
    """Each cell's hit frequency among its labels over all training readings, whatever ``s``.

    ``(hits + 0.5) / (labelled + 1)`` per cell (:func:`shrunk_frequency`), so a never-labelled cell
    gets 0.5: what a map could know from the training drives without the sonar.
    """

    def fit(self, samples: Samples, *, progress: ProgressFn = no_progress) -> Self:
        return self.fit_stats(_training_stats(samples), samples.grid, samples.sensor)

    def fit_stats(self, stats: RangeStats, grid: Grid, sensor: SensorLimits) -> Self:
        self.probabilities_ = base_rates(stats, grid)
        return self

    @classmethod
    def from_parameters(cls, probabilities: FloatArray, grid: Grid) -> BaseRateModel:
        if probabilities.shape != (grid.cells, grid.cells) or not np.all(
            (probabilities > 0) & (probabilities < 1)
        ):
            raise InputError("base-rate probabilities must be (cells, cells) values in (0, 1)")
        model = cls()
        model.probabilities_ = probabilities
        return model

    def predict(self, ranges: NDArray[np.floating]) -> FloatArray:
        """(n, cells, cells) the base rates, the same for every reading (n,) metres."""
        if not hasattr(self, "probabilities_"):
            raise _not_fitted("BaseRateModel")
        n = _readings(ranges).shape[0]
        return np.broadcast_to(self.probabilities_, (n, *self.probabilities_.shape)).copy()


# ------------------------------------------------------------------------ prior


class PriorModel:
    """0.5 everywhere: what a map knows before any reading."""

    def fit(self, samples: Samples, *, progress: ProgressFn = no_progress) -> Self:
        self.grid_ = samples.grid
        return self

    def fit_stats(self, stats: RangeStats, grid: Grid, sensor: SensorLimits) -> Self:
        self.grid_ = grid
        return self

    @classmethod
    def for_grid(cls, grid: Grid) -> PriorModel:
        model = cls()
        model.grid_ = grid
        return model

    def predict(self, ranges: NDArray[np.floating]) -> FloatArray:
        """(n, cells, cells) filled with 0.5."""
        if not hasattr(self, "grid_"):
            raise _not_fitted("PriorModel")
        n = np.shape(ranges)[0]
        return np.full((n, self.grid_.cells, self.grid_.cells), PRIOR)
