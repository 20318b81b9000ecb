"""The input axis and the sufficient statistics: exact against brute force on raw samples."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sonarcal import InputError
from sonarcal.core.samples import SensorLimits
from sonarcal.models.rangestats import InputAxis, stats_from_labels, stats_from_targets
from sonarcal.models.synthetic import ConeArcModel, synthetic_samples


def test_axis_places_inf_on_the_outer_centres() -> None:
    axis = InputAxis(0.2, 3.0, 20)
    centres = axis.centres()
    assert axis.spacing == pytest.approx(2.8 / 17)
    assert centres[0] == pytest.approx(0.2 - 2.8 / 17)
    assert centres[-1] == pytest.approx(3.0 + 2.8 / 17)
    assert centres[1] == pytest.approx(0.2)
    assert centres[-2] == pytest.approx(3.0)
    x = axis.positions(np.array([np.inf, -np.inf, 1.0, 0.05, 9.0]))
    np.testing.assert_allclose(x, [centres[-1], centres[0], 1.0, 0.2, 3.0])
    np.testing.assert_array_equal(axis.ranges_of(x)[:3], [np.inf, -np.inf, 1.0])


def test_axis_refuses_nan_and_bad_limits() -> None:
    with pytest.raises(InputError, match="NaN"):
        InputAxis(0.2, 3.0).positions(np.array([1.0, np.nan]))
    with pytest.raises(InputError, match="min_range < max_range"):
        InputAxis(3.0, 0.2)
    with pytest.raises(InputError, match="at least 4"):
        InputAxis(0.2, 3.0, 3)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 60))
def test_stats_sse_equals_masked_sse_of_raw_samples(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    axis = InputAxis(0.2, 3.0, 6)
    ranges = rng.choice(np.array([0.5, 1.25, 2.0, np.inf, -np.inf]), size=n)
    targets = rng.random((n, 4, 4))
    mask = rng.random((n, 4, 4)) < 0.4
    stats = stats_from_targets(axis, ranges, targets, mask)
    assert stats.max_shift == 0.0  # few distinct readings: grouped exactly
    assert stats.n_labels == mask.sum()
    weights = rng.normal(size=(5, 16))

    def outputs(s: np.ndarray) -> np.ndarray:
        x = axis.positions(s)
        basis = np.stack([x**k for k in range(5)], axis=1)
        return (basis @ weights).reshape(-1, 4, 4)

    expected = float(np.sum(mask * (targets - outputs(ranges)) ** 2))  # brute force on raw rows
    got = stats.sse(outputs(axis.ranges_of(stats.positions)).reshape(stats.positions.shape[0], -1))
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_label_stats_count_hits_and_labels() -> None:
    axis = InputAxis(0.2, 3.0, 6)
    labels = np.full((3, 2, 2), -1, dtype=np.int8)
    labels[0, 0, 0], labels[1, 0, 0], labels[2, 0, 0] = 1, 0, 1
    labels[0, 1, 1] = 0
    stats = stats_from_labels(axis, np.array([1.0, 1.0, np.inf]), labels)
    np.testing.assert_allclose(stats.positions, [1.0, axis.high])
    np.testing.assert_array_equal(stats.samples, [2, 1])
    np.testing.assert_array_equal(stats.counts, [[2, 0, 0, 1], [1, 0, 0, 0]])
    np.testing.assert_array_equal(stats.sums, [[1, 0, 0, 0], [1, 0, 0, 0]])


def test_many_distinct_readings_are_quantised_within_half_a_step() -> None:
    samples = synthetic_samples(3000, rng=np.random.default_rng(0), range_step=1e-5)
    axis = InputAxis(samples.sensor.min_range, samples.sensor.max_range, 20)
    stats = stats_from_labels(axis, samples.ranges, samples.labels)
    assert stats.positions.shape[0] <= axis.lattice_points
    assert 0.0 < stats.max_shift <= axis.step / 2 + 1e-12
    assert stats.n_labels == samples.n_labels
    assert stats.sums.sum() == np.count_nonzero(samples.labels == 1)


def test_coarsened_keeps_totals_and_inf_groups() -> None:
    samples = synthetic_samples(2000, rng=np.random.default_rng(1))
    axis = InputAxis(0.2, 3.0, 20)
    stats = stats_from_labels(axis, samples.ranges, samples.labels)
    coarse = stats.coarsened(0.1)
    assert coarse.positions.shape[0] <= 2 + 29
    np.testing.assert_allclose(coarse.counts.sum(axis=0), stats.counts.sum(axis=0))
    np.testing.assert_allclose(coarse.sums.sum(axis=0), stats.sums.sum(axis=0))
    assert coarse.positions[0] == axis.low
    assert coarse.positions[-1] == axis.high
    n_inf = int(np.count_nonzero(samples.ranges == np.inf))
    assert coarse.samples[-1] == n_inf


def test_synthetic_samples_are_drawn_from_the_model() -> None:
    """The generator's label frequencies match its model (E[g_bin] = g*)."""
    sensor = SensorLimits(0.2, 3.0, 0.5)
    samples = synthetic_samples(6000, rng=np.random.default_rng(2), sensor=sensor)
    truth = ConeArcModel().probability(samples.ranges, samples.grid, sensor)
    mask = samples.labels >= 0
    assert mask.sum() > 20_000
    mean_truth = truth[mask].mean()
    mean_label = (samples.labels[mask] == 1).mean()
    # binomial standard error of the mean is about 0.003 here
    assert abs(mean_truth - mean_label) < 0.012
