"""The information mask: penalised mutual information of range bin and label, by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sonarcal.core.grid import Grid
from sonarcal.core.samples import Samples, SensorLimits
from sonarcal.maps.support import information_mask, penalised_information, range_bins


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
