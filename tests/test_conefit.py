"""The cone train fits to sense-and-drive labels (sonarcal.models.conefit), by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sonarcal.core.grid import Grid
from sonarcal.core.samples import Samples, SensorLimits
from sonarcal.maps.classical import ConeModel
from sonarcal.models.conefit import fit_cone

GRID = Grid(4, 0.5)  # cell centres at ±0.25, ±0.75 m


def _cell(x: float, y: float) -> tuple[int, int]:
    centres = GRID.cell_centres()
    row, col = np.argwhere(np.all(np.isclose(centres, [x, y]), axis=-1))[0]
    return int(row), int(col)


def _samples() -> Samples:
    """Two readings of 0.8 m and one no-echo reading, a 100° cone (half-angle 50°).

    In the cone: (0.25, ±0.25) at ρ 0.35 m lie before the echo (ρ < s − 0.25), (0.75, ±0.25) at
    ρ 0.79 m at the echo; (−0.25, 0.25) lies behind the sensor, outside the cone.
    """
    labels = np.full((3, 4, 4), -1, dtype=np.int8)
    for i in (0, 1):
        labels[(i, *_cell(0.25, 0.25))] = 0
        labels[(i, *_cell(0.25, -0.25))] = 0
        labels[(i, *_cell(0.75, 0.25))] = 1
        labels[(i, *_cell(-0.25, 0.25))] = 1  # outside the cone: only the base rate sees it
    labels[(1, *_cell(0.75, -0.25))] = 0  # the second reading's echo cell is also free
    labels[(2, *_cell(0.25, 0.25))] = 0  # no echo: free
    ranges = np.array([0.8, 0.8, np.inf], dtype=np.float32)
    limits = SensorLimits(0.1, 3.0, math.radians(100.0))
    return Samples(ranges, labels, np.arange(3.0), GRID, limits)


def _logit(p: float) -> float:
    return math.log(p / (1 - p))


def test_the_fitted_cone_by_hand() -> None:
    fitted = fit_cone(_samples(), temper=0.5)
    fit = fitted.pop("fit")
    base = (4 + 0.5) / (10 + 1)  # 4 hits among 10 labelled cells
    free = (0 + 0.5) / (4 + 1)  # readings 1 and 2: two free cells each before the echo
    occupied = (2 + 0.5) / (3 + 1)  # two echo cells hit, one free
    none = (0 + 0.5) / (1 + 1)  # the no-echo reading's one labelled cell in the cone
    assert fit["base_rate"] == pytest.approx(base)
    assert (fit["free"], fit["occupied"], fit["no_echo"]) == pytest.approx((free, occupied, none))
    assert fit["labels"] == {"free": 4, "occupied": 3, "no_echo": 1}
    assert fitted["half_angle"] == pytest.approx(math.radians(50.0))
    sigmoid = lambda x: 1 / (1 + math.exp(-x))  # noqa: E731
    assert fitted["p_free"] == pytest.approx(sigmoid(0.5 * (_logit(free) - _logit(base))))
    assert fitted["p_occ"] == pytest.approx(sigmoid(0.5 * (_logit(occupied) - _logit(base))))
    share = (_logit(none) - _logit(base)) / (_logit(free) - _logit(base))
    assert fitted["no_echo_free"] == pytest.approx(share)
    assert fitted["no_echo_range"] == 3.0
    cone = ConeModel(GRID, math.radians(100.0), **fitted)  # convert builds exactly this
    assert cone.predict(np.array([0.8]))[0][_cell(0.25, 0.25)] < 0.5


def test_no_echo_that_says_nothing_clears_nothing() -> None:
    samples = _samples()
    labels = samples.labels.copy()
    labels[(2, *_cell(0.25, 0.25))] = 1  # the no-echo reading's cell was occupied
    fitted = fit_cone(Samples(samples.ranges, labels, samples.stamps, GRID, samples.sensor))
    assert fitted["no_echo_free"] == 0.0
    assert fitted["half_angle"] == pytest.approx(math.radians(50.0))
