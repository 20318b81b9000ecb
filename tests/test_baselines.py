"""Baselines: the Gaussian model against a scalar oracle of eqs. 3.2–3.3, its fit, the histogram."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sonarcal import Grid, InputError
from sonarcal.core.samples import Samples, SensorLimits
from sonarcal.maps.evidence import BaseRate, Evidence
from sonarcal.models.baselines import (
    BaseRateModel,
    GaussianModel,
    GaussianParameters,
    HistogramModel,
    PriorModel,
    gaussian_probability,
    nelder_mead,
    normal_sf,
)
from sonarcal.models.synthetic import ConeArcModel, synthetic_samples

SENSOR = SensorLimits(0.2, 3.0, 0.5)
PARAMS = GaussianParameters(
    sigma0=0.12, sigma1=0.03, beam=0.3, detection=0.8, p_no_echo=0.1, p_too_close=0.02
)


def test_normal_tail_matches_erfc() -> None:
    z = np.linspace(-8.0, 8.0, 2001)
    exact = np.array([0.5 * math.erfc(v / math.sqrt(2.0)) for v in z])
    assert np.abs(normal_sf(z) - exact).max() < 1.5e-7


def _bayes_oracle(s: float, x: float, y: float, p: GaussianParameters) -> float:
    """Eqs. 3.2–3.3 for one cell at (x, y), written out from the densities (docs/models.md)."""
    r, alpha = math.hypot(x, y), math.atan2(y, x)
    a = p.detection * math.exp(-0.5 * (alpha / p.beam) ** 2) * (r <= SENSOR.max_range)
    span = SENSOR.max_range - SENSOR.min_range
    p_finite = 1.0 - p.p_no_echo - p.p_too_close
    if math.isinf(s) and s > 0:
        b = p.p_no_echo  # the background's mass at "no echo"
        occupied = (1 - a) * b  # a seen, occupied cell always echoes
    elif math.isinf(s):
        b = p.p_too_close
        occupied = (1 - a) * b + a * (1.0 if r < SENSOR.min_range else b)
    else:
        b = p_finite / span
        survival = p.p_no_echo + p_finite * (SENSOR.max_range - s) / span
        sigma = p.sigma0 + p.sigma1 * r
        z = (s - r) / sigma
        tail = 0.5 * math.erfc(z / math.sqrt(2.0))
        density = math.exp(-0.5 * z * z) / (math.sqrt(2 * math.pi) * sigma)
        occupied = (1 - a) * b + a * (b * tail + density * survival)
    empty = b
    prior = 0.5
    evidence = occupied * prior + empty * (1 - prior)  # eq. 3.3
    return occupied * prior / evidence  # eq. 3.2


@pytest.mark.parametrize("s", [0.3, 0.9, 1.4, 2.6, math.inf, -math.inf])
def test_gaussian_model_is_bayes_rule_on_its_sensor_model(s: float) -> None:
    grid = Grid(8, 0.25)
    out = gaussian_probability(np.array([s]), grid, SENSOR, PARAMS)[0]
    centres = grid.cell_centres()
    expected = np.array(
        [[_bayes_oracle(s, *centres[i, j], PARAMS) for j in range(8)] for i in range(8)]
    )
    np.testing.assert_allclose(out, expected, rtol=1e-6, atol=1e-7)


def test_gaussian_model_shape_of_the_grid() -> None:
    grid = Grid(16, 0.25)
    out = gaussian_probability(np.array([1.1, np.inf]), grid, SENSOR, PARAMS)
    points = np.array([[1.1, 0.1], [0.6, 0.1], [-1.5, 0.1], [1.9, 0.1]])
    row, col, _ = grid.cell_index(points)
    echo, front, behind, beyond = (out[0, r, c] for r, c in zip(row, col, strict=True))
    assert echo > 0.8  # the arc at the reading
    assert front < 0.3  # free space in front of it
    assert behind == pytest.approx(0.5, abs=1e-6)  # outside the beam: the prior
    assert beyond == pytest.approx(0.5, abs=0.01)  # shadowed by the echo
    a = PARAMS.detection * math.exp(-0.5 * (math.atan2(0.125, 0.625) / PARAMS.beam) ** 2)
    assert out[1, row[1], col[1]] == pytest.approx((1 - a) / (2 - a), rel=1e-6)  # no echo: free


def _draw(n: int, model: GaussianParameters, grid: Grid, seed: int) -> Samples:
    rng = np.random.default_rng(seed)
    ranges = np.round(rng.uniform(SENSOR.min_range, SENSOR.max_range, n), 2)
    kind = rng.random(n)
    ranges[kind < model.p_no_echo] = np.inf
    ranges[(kind >= model.p_no_echo) & (kind < model.p_no_echo + model.p_too_close)] = -np.inf
    truth = gaussian_probability(ranges, grid, SENSOR, model)
    mask = rng.random(truth.shape) < 0.5
    labels = np.where(mask, (rng.random(truth.shape) < truth).astype(np.int8), np.int8(-1))
    return Samples(
        ranges.astype(np.float32), labels.astype(np.int8), np.arange(n) * 0.1, grid, SENSOR
    )


def test_gaussian_model_with_a_per_cell_prior_is_bayes_rule() -> None:
    grid = Grid(8, 0.25)
    prior = np.linspace(0.02, 0.9, 64).reshape(8, 8)
    out = gaussian_probability(np.array([0.9, np.inf]), grid, SENSOR, PARAMS, prior)
    half = gaussian_probability(np.array([0.9, np.inf]), grid, SENSOR, PARAMS)
    ratio = half / (1.0 - half)  # L, from the prior-0.5 model
    np.testing.assert_allclose(out, ratio * prior / (ratio * prior + 1.0 - prior), rtol=1e-9)
    row, col, _ = grid.cell_index(np.array([[-0.6, 0.1]]))
    assert out[0, row[0], col[0]] == pytest.approx(prior[row[0], col[0]])  # behind: the prior


def test_gaussian_fit_is_a_cone_with_the_base_rate_outside() -> None:
    """Mostly free cells off the beam (as sense-and-drive labels them) must not widen the beam."""
    grid = Grid(16, 0.25)
    truth = ConeArcModel(beam=0.25, p_background=0.03, p_free=0.02, p_peak=0.8)
    samples = synthetic_samples(6000, rng=np.random.default_rng(0), grid=grid, model=truth)
    model = GaussianModel().fit(samples)
    base = BaseRateModel().fit(samples).probabilities_
    assert 0.1 < model.params_.beam < 0.5  # rad; prior 0.5 off the beam made it 2π, a ring
    np.testing.assert_array_equal(model.prior_, base)
    centres = grid.cell_centres()
    alpha = np.abs(np.arctan2(centres[..., 1], centres[..., 0]))
    out = model.predict(np.array([1.5]))[0]
    outside = alpha > 8 * model.params_.beam
    np.testing.assert_allclose(out[outside], base[outside], atol=1e-6)
    assert base[outside].max() < 0.15  # near 0 off the beam
    row, col, _ = grid.cell_index(np.array([[1.55, 0.05], [0.6, 0.05]]))
    echo, front = (out[r, c] for r, c in zip(row, col, strict=True))
    assert echo > base[row[0], col[0]] + 0.2  # the arc at the reading, well above the base rate
    assert front < base[row[1], col[1]]  # free space in front of it


def test_nelder_mead_finds_the_rosenbrock_minimum() -> None:
    def rosenbrock(x: np.ndarray) -> float:
        return float((1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2)

    best, value = nelder_mead(rosenbrock, np.array([-1.2, 1.0]), max_evals=3000, tol=1e-14)
    np.testing.assert_allclose(best, [1.0, 1.0], atol=1e-3)
    assert value < 1e-6


def _histogram_samples() -> Samples:
    """Ten readings each at 0.5, 1.0, 1.5 and 2.0 m and four no-echo readings, on a 2 × 2 grid."""
    grid = Grid(2, 0.5)
    ranges = np.repeat([0.5, 1.0, 1.5, 2.0, np.inf], [10, 10, 10, 10, 4]).astype(np.float32)
    labels = np.full((44, 2, 2), -1, dtype=np.int8)
    labels[:20, 0, 0] = np.tile([1, 0, 0, 0, 0], 4)  # below 1.25 m: 4 hits in 20
    labels[20:40, 0, 0] = 1  # above: 20 hits in 20
    labels[40:, 0, 0] = 0  # no echo: 0 in 4
    labels[40:, 1, 1] = 1
    return Samples(ranges, labels, np.arange(44.0), grid, SENSOR)


def test_histogram_bins_and_frequencies_by_hand() -> None:
    model = HistogramModel(min_count=20).fit(_histogram_samples())
    # 40 finite readings / 20 per bin = 2 equal-count bins, split half-way between 1.0 and 1.5
    np.testing.assert_allclose(model.edges_, [0.2, 1.25, 3.0])
    out = model.predict(np.array([0.7, 2.9, np.inf, -np.inf]))
    assert out[0, 0, 0] == pytest.approx((4 + 0.5) / (20 + 1))
    assert out[1, 0, 0] == pytest.approx((20 + 0.5) / (20 + 1))
    assert out[2, 0, 0] == pytest.approx(0.5 / 5)
    assert out[2, 1, 1] == pytest.approx(4.5 / 5)
    assert out[0, 1, 1] == 0.5  # never labelled in that bin
    np.testing.assert_array_equal(out[3], 0.5)  # no -inf readings were seen


def test_base_rate_is_each_cells_label_frequency_by_hand() -> None:
    model = BaseRateModel().fit(_histogram_samples())
    # cell (0, 0): 4 + 20 + 0 hits in 44 labels; (1, 1): 4 in 4; (0, 1), (1, 0) never labelled
    expected = np.array([[(24 + 0.5) / (44 + 1), 0.5], [0.5, (4 + 0.5) / (4 + 1)]])
    out = model.predict(np.array([0.3, 2.0, np.inf, -np.inf]))
    assert out.shape == (4, 2, 2)
    for grid in out:
        np.testing.assert_allclose(grid, expected)
    back = BaseRateModel.from_parameters(model.probabilities_, Grid(2, 0.5))
    np.testing.assert_array_equal(back.predict(np.array([1.0]))[0], expected)
    with pytest.raises(InputError, match="base-rate"):
        BaseRateModel.from_parameters(np.full((3, 3), 0.5), Grid(2, 0.5))


def test_the_base_rate_model_gives_convert_no_evidence_at_all() -> None:
    """Its output is the same for every reading, so its mean over the readings is that output
    exactly: a sum's rounding left ±1e-14 in the map, scored as a (worse than chance) ranking."""
    model = BaseRateModel.from_parameters(np.array([[0.1, 0.3], [0.07, 0.9]]), Grid(2, 0.5))
    base = BaseRate(model)
    ranges = np.random.default_rng(3).uniform(0.2, 4.0, 1000)
    for part in np.array_split(ranges, 7):
        base.add(part)
    mean = base.mean()
    assert mean is not None
    np.testing.assert_array_equal(mean, model.probabilities_)
    np.testing.assert_array_equal(Evidence(model, mean)(ranges), 0.0)


def test_prior_and_unfitted_models() -> None:
    samples = _histogram_samples()
    prior = PriorModel().fit(samples)
    np.testing.assert_array_equal(prior.predict(np.array([1.0, np.inf])), np.full((2, 2, 2), 0.5))
    for model in (GaussianModel(), HistogramModel(), BaseRateModel(), PriorModel()):
        with pytest.raises(InputError, match="not fitted"):
            model.predict(np.array([1.0]))


def test_baselines_refuse_samples_without_labels() -> None:
    samples = _histogram_samples()
    empty = Samples(
        samples.ranges, np.full_like(samples.labels, -1), samples.stamps, samples.grid, SENSOR
    )
    with pytest.raises(InputError, match="no labelled cells"):
        GaussianModel().fit(empty)
