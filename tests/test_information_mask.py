"""The information mask (penalised mutual information of range bin and label, by hand) and the
fusion policy that applies it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sonarcal.core.grid import Grid
from sonarcal.core.samples import Samples, SensorLimits
from sonarcal.maps.evidence import Evidence
from sonarcal.models.support import (
    FusionPolicy,
    information_mask,
    penalised_information,
    range_bins,
)


def _samples() -> Samples:
    labels = np.full((4, 2, 2), -1, dtype=np.int8)
    labels[:, 0, 0] = [1, 1, 0, 0]  # occupied at s = 0.5, free at s = 2.0: depends on s
    labels[:, 0, 1] = 0  # always free: nothing to learn from s
    ranges = np.array([0.5, 0.5, 2.0, 2.0], dtype=np.float32)
    return Samples(ranges, labels, np.arange(4.0), Grid(2, 0.25), SensorLimits(0.15, 5.0))


def _h(p: float) -> float:
    return -(p * math.log(p) + (1 - p) * math.log(1 - p))


def test_penalised_information_by_hand() -> None:
    info = penalised_information(_samples())
    # cell (0, 0): bins p̂ = 2.5/3 and 0.5/3, overall 2.5/5 = 0.5
    assert info[0, 0] == pytest.approx(_h(0.5) - _h(2.5 / 3))
    # cell (0, 1): p̂ = 0.5/3 in both bins, overall 0.5/5: the smoothing's charge, negative
    assert info[0, 1] == pytest.approx(_h(0.1) - _h(0.5 / 3))
    assert info[0, 1] < 0
    assert info[1, 0] == 0.0  # never labelled
    np.testing.assert_array_equal(information_mask(_samples()), [[True, False], [False, False]])


def test_range_bins() -> None:
    edges = np.array([0.0, 1.0, 2.0])
    got = range_bins(np.array([0.5, 1.5, 9.0, np.inf, -np.inf]), edges)
    np.testing.assert_array_equal(got, [0, 1, 1, 2, 3])


def test_the_fusion_policy_keeps_the_mask_tempers_and_drops_no_echo() -> None:
    mask = np.array([[True, False], [False, True]])
    policy = FusionPolicy(mask, temper=0.25, no_echo=False)
    probabilities = np.full((2, 2, 2), 0.8)
    evidence = Evidence(ConstantModel(0.8), None, policy).of_probabilities(
        probabilities, np.array([1.0, np.inf])
    )
    lo = math.log(0.8 / 0.2)
    np.testing.assert_allclose(evidence[0], [[0.25 * lo, 0.0], [0.0, 0.25 * lo]])
    np.testing.assert_array_equal(evidence[1], 0.0)  # a no-echo reading adds nothing
    counting = Evidence(ConstantModel(0.8), None, FusionPolicy(mask, temper=1.0, no_echo=True))
    np.testing.assert_allclose(counting(np.array([np.inf]))[0], [[lo, 0.0], [0.0, lo]])
    plain = Evidence(ConstantModel(0.8), None)  # no policy: every cell, full weight
    np.testing.assert_allclose(plain(np.array([np.inf]))[0], np.full((2, 2), lo))
    with pytest.raises(ValueError, match="temper"):
        FusionPolicy(mask, temper=0.0)


def test_the_learned_policy_masks_what_the_samples_inform() -> None:
    policy = FusionPolicy.learned(_samples())
    assert (policy.bin_width, policy.temper, policy.no_echo, policy.novelty_window) == (
        0.1,
        1.0,
        False,
        100,
    )
    np.testing.assert_array_equal(policy.mask, information_mask(_samples(), bin_width=0.1))
    assert policy.to_json()["mask_cells"] == int(policy.mask.sum())


class ConstantModel:
    """A predictor of one probability everywhere (2 × 2 cells)."""

    def __init__(self, p: float) -> None:
        self.p = p

    def predict(self, ranges: np.ndarray) -> np.ndarray:
        return np.full((np.asarray(ranges).shape[0], 2, 2), self.p)


def test_a_rings_pooled_samples_are_masked_on_one_transducers_share() -> None:
    one = _samples()
    pooled = Samples(
        np.tile(one.ranges, 8),
        np.tile(one.labels, (8, 1, 1)),
        np.arange(32.0),
        one.grid,
        one.sensor,
    )  # eight alike transducers, each reading as the one did
    np.testing.assert_allclose(
        penalised_information(pooled, share=1 / 8), penalised_information(one)
    )
    # eight times the counts: the smoothing charges less, every cell looks more informative
    assert (penalised_information(pooled)[:, 0] > penalised_information(one)[:, 0] - 1e-12).all()
    assert penalised_information(pooled)[0, 0] > penalised_information(one)[0, 0]
    policy = FusionPolicy.learned(pooled, transducers=8)
    assert policy.temper == 1 / 8
    np.testing.assert_array_equal(policy.mask, FusionPolicy.learned(one).mask)
    assert FusionPolicy.learned(one).temper == 1.0
