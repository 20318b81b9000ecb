"""The RBF network: gradients, a least-squares oracle, recovering a known P(occ | s), delta rule."""

from __future__ import annotations

import numpy as np
import pytest

from sonarcal import Grid, InputError
from sonarcal.core.samples import Samples, SensorLimits
from sonarcal.models.deltarule import DeltaState, SparseSamples
from sonarcal.models.fastfit import ReducedObjective
from sonarcal.models.network import RBFNetwork
from sonarcal.models.rangestats import InputAxis, stats_from_labels
from sonarcal.models.rbf import design
from sonarcal.models.synthetic import ConeArcModel

SENSOR = SensorLimits(0.2, 3.0, 0.5)


def cell_subset_samples(
    n: int,
    *,
    seed: int,
    grid: Grid,
    model: ConeArcModel,
    fraction: float = 0.3,
    p_no_echo: float = 0.1,
    p_too_close: float = 0.03,
    range_step: float = 0.01,
) -> tuple[Samples, np.ndarray, np.ndarray]:
    """Readings on a ``range_step`` lattice; a random subset of cells labelled ~ Bernoulli(truth).

    Returns (samples, truth (n, c, c), mask (n, c, c)).
    """
    rng = np.random.default_rng(seed)
    ranges = np.round(rng.uniform(SENSOR.min_range, SENSOR.max_range, n) / range_step) * range_step
    kind = rng.random(n)
    ranges[kind < p_no_echo] = np.inf
    ranges[(kind >= p_no_echo) & (kind < p_no_echo + p_too_close)] = -np.inf
    truth = model.probability(ranges, grid, SENSOR)
    mask = rng.random(truth.shape) < fraction
    labels = np.where(mask, (rng.random(truth.shape) < truth).astype(np.int8), np.int8(-1))
    samples = Samples(
        ranges.astype(np.float32), labels.astype(np.int8), 0.1 * np.arange(n), grid, SENSOR
    )
    return samples, truth, mask


PROBE = np.concatenate([np.round(np.linspace(0.2, 3.0, 57), 3), [np.inf, -np.inf]])


@pytest.fixture(scope="module")
def big() -> tuple[Samples, np.ndarray, np.ndarray]:
    """16 × 16 cells of 0.25 m would do as well; 8 × 8 of 0.5 m covers the same 4 m, faster."""
    return cell_subset_samples(20_000, seed=0, grid=Grid(8, 0.5), model=ConeArcModel())


@pytest.fixture(scope="module")
def small() -> tuple[Samples, np.ndarray, np.ndarray]:
    return cell_subset_samples(
        2000, seed=3, grid=Grid(4, 0.5), model=ConeArcModel(beam=0.6), fraction=0.5, range_step=0.02
    )


# ------------------------------------------------------------------ gradients


@pytest.mark.parametrize("learn_centres", [False, True])
def test_reduced_gradient_matches_finite_differences(
    small: tuple[Samples, np.ndarray, np.ndarray], learn_centres: bool
) -> None:
    samples = small[0]
    axis = InputAxis(SENSOR.min_range, SENSOR.max_range, 8)
    stats = stats_from_labels(axis, samples.ranges, samples.labels)
    objective = ReducedObjective(stats, np.arange(8.0), learn_centres)
    objective.ridge = 3.0
    rng = np.random.default_rng(1)
    theta = objective.pack(np.arange(8.0) + rng.normal(0, 0.2, 8), rng.uniform(0.3, 3.0, 8))
    _, grad, _ = objective(theta)
    h = 1e-6
    numeric = np.array(
        [
            (objective(theta + e)[0] - objective(theta - e)[0]) / (2 * h)
            for e in h * np.eye(theta.size)
        ]
    )
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-9)
    assert np.abs(grad).max() > 1e-5  # not a trivially flat point


@pytest.mark.parametrize("learn_centres", [False, True])
def test_delta_step_is_minus_rate_times_sample_gradient(learn_centres: bool) -> None:
    """One delta-rule step changes every parameter by −γ ∂e/∂θ of that sample's squared error."""
    rng = np.random.default_rng(4)
    hidden, cells = 6, 9
    centres, widths = np.arange(6.0), rng.uniform(0.4, 1.5, 6)
    weights_t = rng.normal(0, 0.3, (cells, hidden))
    z, idx, target = 2.3, np.array([1, 4, 7]), np.array([1.0, 0.0, 1.0])

    def error(c: np.ndarray, w: np.ndarray, wt: np.ndarray) -> float:
        h = design(np.array([z]), c, w)[0]
        return float(np.sum((target - 0.5 - wt[idx] @ h) ** 2))

    data = SparseSamples(np.array([z]), np.array([0, 3]), idx, target)
    state = DeltaState(centres.copy(), widths.copy(), weights_t.copy())
    rate = 1e-3
    state.epoch(data, np.array([0]), rate, learn_centres)
    eps = 1e-6
    grad_w = np.array(
        [
            (error(centres, widths + e, weights_t) - error(centres, widths - e, weights_t))
            / (2 * eps)
            for e in eps * np.eye(hidden)
        ]
    )
    np.testing.assert_allclose((state.widths - widths) / -rate, grad_w, rtol=1e-5, atol=1e-8)
    for cell in idx:
        for j in range(hidden):
            bump = np.zeros_like(weights_t)
            bump[cell, j] = eps
            g = (
                error(centres, widths, weights_t + bump) - error(centres, widths, weights_t - bump)
            ) / (2 * eps)
            assert (state.weights_t[cell, j] - weights_t[cell, j]) / -rate == pytest.approx(
                g, rel=1e-5, abs=1e-8
            )
    untouched = np.setdiff1d(np.arange(cells), idx)
    np.testing.assert_array_equal(state.weights_t[untouched], weights_t[untouched])
    if learn_centres:
        grad_c = np.array(
            [
                (error(centres + e, widths, weights_t) - error(centres - e, widths, weights_t))
                / (2 * eps)
                for e in eps * np.eye(hidden)
            ]
        )
        np.testing.assert_allclose((state.centres - centres) / -rate, grad_c, rtol=1e-5, atol=1e-8)
    else:
        np.testing.assert_array_equal(state.centres, centres)


# ------------------------------------------------------------ least squares


def test_fast_with_frozen_widths_equals_least_squares_oracle(
    small: tuple[Samples, np.ndarray, np.ndarray],
) -> None:
    """epochs=0 leaves the widths at half the spacing: the weights must be exact ridge LS."""
    samples = small[0]
    ridge = 0.7
    net = RBFNetwork(8, ridge=ridge, epochs=0, validation_fraction=0.0).fit(samples)
    axis = net.axis_
    # 143 distinct readings (2 cm steps and ±inf) < 225 lattice points: grouped exactly
    assert stats_from_labels(axis, samples.ranges, samples.labels).max_shift == 0.0
    np.testing.assert_allclose(net.widths_, axis.spacing / 2)
    np.testing.assert_allclose(net.centres_, axis.centres())
    # oracle: per cell, ordinary least squares on the raw labelled samples, ridge as extra rows
    hidden = np.exp(
        -0.5 * ((axis.positions(samples.ranges)[:, None] - net.centres_) / net.widths_) ** 2
    )
    labels = samples.labels.reshape(len(samples), -1)
    for cell in range(labels.shape[1]):
        rows = labels[:, cell] >= 0
        a = np.vstack([hidden[rows], np.sqrt(ridge) * np.eye(8)])
        b = np.concatenate([labels[rows, cell] - 0.5, np.zeros(8)])
        expected = np.linalg.lstsq(a, b, rcond=None)[0]
        np.testing.assert_allclose(
            net.weights_.reshape(8, -1)[:, cell], expected, rtol=1e-8, atol=1e-10
        )


# ----------------------------------------------------------------- recovery


def test_fast_recovers_the_true_probability(big: tuple[Samples, np.ndarray, np.ndarray]) -> None:
    """20k readings, 30 % of the cells labelled: max |error| < 0.15, mean < 0.025.

    Measured: max 0.10, mean 0.014 over 57 ranges and ±inf, all 64 cells.
    """
    samples = big[0]
    net = RBFNetwork().fit(samples)
    truth = ConeArcModel().probability(PROBE, samples.grid, SENSOR)
    error = np.abs(net.predict(PROBE) - truth)
    assert error.max() < 0.15
    assert error.mean() < 0.025
    # no echo is learned as a grid of its own: its free beam, unlike any finite reading's
    assert np.abs(net.predict(np.array([np.inf]))[0] - truth[-2]).max() < 0.1
    history = net.history_
    assert min(history["validation_loss"]) < history["validation_loss"][0]
    assert len(history["step"]) == len(history["seconds"]) == len(history["train_loss"])


def test_binary_labels_and_true_probabilities_give_nearly_the_same_network(
    big: tuple[Samples, np.ndarray, np.ndarray],
) -> None:
    """E[g_bin] = g*: training on 0/1 labels approximates training on the probabilities.

    Mean difference below 0.025 (measured 0.014), and it shrinks as samples are added (0.026
    with a quarter of the samples: the 1/√n of a statistical error, not a bias).
    """
    samples, truth, mask = big
    on_probabilities = RBFNetwork().fit_targets(
        samples.ranges, truth, mask, grid=samples.grid, sensor=SENSOR
    )
    on_labels = RBFNetwork().fit(samples)
    gap_all = np.abs(on_labels.predict(PROBE) - on_probabilities.predict(PROBE))
    assert gap_all.mean() < 0.025
    few = samples.select(slice(0, 5000))
    on_few = RBFNetwork().fit(few)
    gap_few = np.abs(on_few.predict(PROBE) - on_probabilities.predict(PROBE))
    assert gap_all.mean() < 0.75 * gap_few.mean()  # ~1/√n: 4× the samples, half the gap


def test_delta_rule_converges_towards_the_fast_optimum(
    small: tuple[Samples, np.ndarray, np.ndarray],
) -> None:
    """Both minimise the same objective; the delta rule's loss falls to within 0.1 % of fast's.

    Measured: 0.05 % above after 15 epochs; the mean prediction gap falls from 0.038 to 0.016.
    """
    samples = small[0]
    fast = RBFNetwork(8, ridge=1.0, validation_fraction=0.0).fit(samples)
    delta = RBFNetwork(
        8, optimizer="delta", ridge=1.0, validation_fraction=0.0, epochs=15, learning_rate=0.01
    ).fit(samples)
    optimum = fast.history_["train_loss"][-1]
    curve = np.array(delta.history_["train_loss"])
    assert curve[-1] < curve[1] < curve[0]
    assert curve.min() == pytest.approx(optimum, rel=1e-3)
    assert curve.min() >= optimum * (1 - 2e-4)  # fast is at the optimum: delta cannot beat it
    early = RBFNetwork(
        8, optimizer="delta", ridge=1.0, validation_fraction=0.0, epochs=1, learning_rate=0.01
    ).fit(samples)
    probe = PROBE[:-1]
    assert (
        np.abs(delta.predict(probe) - fast.predict(probe)).mean()
        < np.abs(early.predict(probe) - fast.predict(probe)).mean()
    )


# ----------------------------------------------------------- the estimator


def test_predict_refuses_an_unfitted_network() -> None:
    with pytest.raises(InputError, match="not fitted"):
        RBFNetwork().predict(np.array([1.0]))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"hidden": 3}, "--hidden"),
        ({"optimizer": "adam"}, "optimizer"),
        ({"learning_rate": 0.0}, "--learning-rate"),
        ({"validation_fraction": 1.0}, "--validation-fraction"),
        ({"epochs": -1}, "--epochs"),
        ({"ridge": 0.0}, "ridge"),
    ],
)
def test_bad_hyper_parameters_are_input_errors(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(InputError, match=match):
        RBFNetwork(**kwargs)  # type: ignore[arg-type]


def test_predict_shape_dtype_and_clipping(small: tuple[Samples, np.ndarray, np.ndarray]) -> None:
    net = RBFNetwork(8, epochs=3).fit(small[0])
    out = net.predict(np.array([0.5, np.inf, -np.inf, 2.0], dtype=np.float32))
    assert out.shape == (4, 4, 4)
    assert out.dtype == np.float64
    assert out.min() >= 0.0
    assert out.max() <= 1.0
    with pytest.raises(InputError, match="NaN"):
        net.predict(np.array([np.nan]))


def test_validation_split_is_by_time_not_by_row(
    small: tuple[Samples, np.ndarray, np.ndarray],
) -> None:
    samples = small[0]
    order = np.random.default_rng(0).permutation(len(samples))
    shuffled = samples.select(order)
    a = RBFNetwork(8, epochs=5).fit(samples)
    b = RBFNetwork(8, epochs=5).fit(shuffled)
    np.testing.assert_allclose(a.weights_, b.weights_, rtol=1e-9, atol=1e-12)
    assert a.n_validation_ == b.n_validation_ == 400


def test_delta_is_deterministic_given_the_seed(
    small: tuple[Samples, np.ndarray, np.ndarray],
) -> None:
    samples = small[0]
    runs = [
        RBFNetwork(8, optimizer="delta", epochs=2, seed=seed).fit(samples) for seed in (5, 5, 6)
    ]
    np.testing.assert_array_equal(runs[0].weights_, runs[1].weights_)
    np.testing.assert_array_equal(runs[0].widths_, runs[1].widths_)
    assert not np.array_equal(runs[0].weights_, runs[2].weights_)


def test_no_labels_in_the_training_part_is_an_input_error(
    small: tuple[Samples, np.ndarray, np.ndarray],
) -> None:
    samples = small[0]
    empty = Samples(
        samples.ranges, np.full_like(samples.labels, -1), samples.stamps, samples.grid, SENSOR
    )
    with pytest.raises(InputError, match="no labelled cells"):
        RBFNetwork().fit(empty)


def test_partial_fit_moves_masked_cells_towards_targets_only(
    small: tuple[Samples, np.ndarray, np.ndarray],
) -> None:
    net = RBFNetwork(8, epochs=5).fit(small[0])
    before = net.predict(np.array([1.5]))[0]
    target = np.zeros((1, 4, 4))
    mask = np.zeros((1, 4, 4), dtype=bool)
    mask[0, 2, 3] = True
    weights_before = net.weights_.copy()
    for _ in range(200):
        net.partial_fit(np.array([1.5]), target, mask, learning_rate=0.05)
    after = net.predict(np.array([1.5]))[0]
    assert after[2, 3] < 0.02 < before[2, 3]
    unmasked = np.ones((4, 4), dtype=bool)
    unmasked[2, 3] = False
    np.testing.assert_array_equal(net.weights_[:, unmasked], weights_before[:, unmasked])
    with pytest.raises(InputError, match="shape"):
        net.partial_fit(np.array([1.0]), target[:, :2], mask, learning_rate=0.1)
