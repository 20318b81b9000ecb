"""Brier, log-loss and ECE against values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sonarcal import InputError
from sonarcal.models.metrics import (
    LOG_LOSS_EPS,
    ScoreAccumulator,
    brier_score,
    expected_calibration_error,
    log_loss,
    score,
)


def _tiny() -> tuple[np.ndarray, np.ndarray]:
    p = np.array([[[0.2, 0.9], [0.5, 0.7]]])
    y = np.array([[[0, 1], [1, -1]]], dtype=np.int8)
    return p, y


def test_masked_scores_by_hand() -> None:
    p, y = _tiny()  # the unknown cell (p = 0.7) must not count
    assert brier_score(p, y) == pytest.approx((0.2**2 + 0.1**2 + 0.5**2) / 3)
    assert log_loss(p, y) == pytest.approx(-(math.log(0.8) + math.log(0.9) + math.log(0.5)) / 3)
    # bins [0.2, 0.3): y 0 p 0.2; [0.9, 1]: y 1 p 0.9; [0.5, 0.6): y 1 p 0.5
    assert expected_calibration_error(p, y) == pytest.approx((0.2 + 0.1 + 0.5) / 3)
    assert score(p, y).n_labels == 3


def test_ece_pools_a_bin_before_taking_the_gap() -> None:
    p = np.array([[[0.61, 0.69, 0.65, 0.05]]])
    y = np.array([[[1, 0, 1, 0]]], dtype=np.int8)
    # bin [0.6, 0.7): mean y 2/3, mean p 0.65, weight 3/4; bin [0, 0.1): gap 0.05, weight 1/4
    assert expected_calibration_error(p, y) == pytest.approx(0.75 * abs(2 / 3 - 0.65) + 0.25 * 0.05)


def test_log_loss_clips_confident_misses_and_one_goes_to_the_last_bin() -> None:
    p = np.array([[[0.0, 1.0]]])
    y = np.array([[[1, 1]]], dtype=np.int8)
    assert log_loss(p, y) == pytest.approx(
        -(math.log(LOG_LOSS_EPS) + math.log(1 - LOG_LOSS_EPS)) / 2
    )
    assert expected_calibration_error(p, y) == pytest.approx((1.0 + 0.0) / 2)
    assert brier_score(p, y) == pytest.approx(0.5)


def test_groups_and_chunks_add_up() -> None:
    rng = np.random.default_rng(0)
    p = rng.random((40, 3, 3))
    y = rng.integers(-1, 2, size=(40, 3, 3)).astype(np.int8)
    groups = rng.integers(0, 3, size=40)
    acc = ScoreAccumulator(3)
    for start in range(0, 40, 7):
        acc.add(p[start : start + 7], y[start : start + 7], groups[start : start + 7])
    whole = score(p, y)
    assert acc.score().n_labels == whole.n_labels
    assert acc.score().brier == pytest.approx(whole.brier)
    assert acc.score().log_loss == pytest.approx(whole.log_loss)
    assert acc.score().ece == pytest.approx(whole.ece)
    for g in range(3):
        alone = score(p[groups == g], y[groups == g])
        assert acc.score(g).brier == pytest.approx(alone.brier)
        assert acc.score(g).ece == pytest.approx(alone.ece)
        assert acc.score(g).n_labels == alone.n_labels


def test_no_labels_give_nan_and_shapes_must_agree() -> None:
    p = np.full((2, 2, 2), 0.3)
    y = np.full((2, 2, 2), -1, dtype=np.int8)
    result = score(p, y)
    assert result.n_labels == 0
    assert math.isnan(result.brier)
    assert math.isnan(result.ece)
    with pytest.raises(InputError, match="differ"):
        score(p[:1], y)
