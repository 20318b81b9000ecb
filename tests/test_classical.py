"""Classical sensor models: the plain cone and ROS range_sensor_layer's model, by hand."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sonarcal.core.grid import Grid
from sonarcal.errors import InputError
from sonarcal.maps.classical import ConeModel, RangeSensorLayerModel, classical_model
from sonarcal.maps.convert import ConvertOptions, convert_logs
from sonarcal.models.modelfile import load_model
from tests.conftest import REPO

FOV = math.radians(30.0)


def test_the_cone_by_hand() -> None:
    grid = Grid(16, 0.25)  # centres at ±0.125, ±0.375, …
    p = ConeModel(grid, FOV, samples=1).predict(np.array([1.0]))[0]
    # (row 8, col 11): x 0.875, y 0.125: ρ 0.8839, β 8.13°, |ρ − 1| ≤ 0.125 → the arc
    beta = math.atan2(0.125, 0.875)
    lo = math.log(0.7 / 0.3) * (1.0 - (beta / (FOV / 2)) ** 2)
    assert p[8, 11] == pytest.approx(1.0 / (1.0 + math.exp(-lo)))
    # (row 8, col 10): x 0.625: ρ 0.6374 < 1 − 0.125 → free
    beta = math.atan2(0.125, 0.625)
    lo = math.log(0.3 / 0.7) * (1.0 - (beta / (FOV / 2)) ** 2)
    assert p[8, 10] == pytest.approx(1.0 / (1.0 + math.exp(-lo)))
    assert p[8, 12] == 0.5  # ρ 1.132: beyond the arc
    assert p[8, 9] == 0.5  # β 18.4°: outside the cone
    assert p[8, 5] == 0.5  # behind the sensor
    np.testing.assert_array_equal(ConeModel(grid, FOV).predict(np.array([np.inf, -np.inf])), 0.5)


def test_the_cone_averages_log_odds_over_sub_points() -> None:
    grid = Grid(16, 0.25)
    coarse = ConeModel(grid, FOV, samples=1).predict(np.array([1.5]))[0]
    fine = ConeModel(grid, FOV, samples=4).predict(np.array([1.5]))[0]
    assert fine[8, 9] < 0.5 == coarse[8, 9]  # a cell the centre misses has part in the cone
    assert np.abs(fine - 0.5).max() <= np.abs(coarse - 0.5).max() + 1e-12


def test_range_sensor_layer_by_hand() -> None:
    grid = Grid(15, 0.25)  # an odd grid: row 7 lies on the boresight, col c at x = (c − 7)/4
    model = RangeSensorLayerModel(grid, FOV, samples=1)
    p2, p15, p1 = model.predict(np.array([2.0, 1.5, 1.0]))
    # r = 2, d·r = 0.5, φ = 0.5 < r − 2dr: (1 − λ)/2 with λ = δ(0.5) = 1 − (1 + tanh(−1.4))/2
    assert p2[7, 9] == pytest.approx(0.028662, abs=1e-6)
    # r = 1.5, d·r = 0.375: φ = 1.0 in the rise, φ = 1.5 the peak (J = 0): λ/2 + 1/2
    assert p15[7, 11] == pytest.approx(0.308341, abs=1e-6)
    assert p15[7, 13] == pytest.approx(0.615738, abs=1e-6)
    assert p15[7, 14] == pytest.approx(0.527708, abs=1e-6)  # φ = 1.75: J = −2/3, past the peak
    assert p1[7, 13] == 0.5  # r = 1: φ = 1.5 ≥ r + dr
    assert p15[11, 11] == 0.5  # 45° off the boresight: γ = 0
    # clear_on_max_reading = false: a no-echo reading changes nothing
    np.testing.assert_array_equal(model.predict(np.array([np.inf])), 0.5)


def test_classical_model_by_name() -> None:
    grid = Grid()
    assert isinstance(classical_model("cone", grid, FOV), ConeModel)
    assert isinstance(classical_model("range-sensor-layer", grid, FOV), RangeSensorLayerModel)
    tuned = classical_model("tuned-cone", grid, FOV, tuned={"p_occ": 0.9, "arc": 2.0})
    assert isinstance(tuned, ConeModel)
    assert tuned.p_occ == 0.9
    with pytest.raises(ValueError, match="tuned cone"):
        classical_model("tuned-cone", grid, FOV)
    with pytest.raises(ValueError, match="unknown"):
        classical_model("sphere", grid, FOV)


def test_convert_compares_the_classical_models(tmp_path: Path) -> None:
    samples = REPO / "data_samples"
    model = load_model(samples / "model.npz")
    result = convert_logs(
        [samples / "test_drive.mcap"],
        model,
        tmp_path / "grids.mcap",
        ConvertOptions(compare=("cone", "range-sensor-layer", "tuned-cone")),
        force=False,
    )
    assert result.summary.ground_truth is not None
    models = result.summary.ground_truth.models
    assert set(models) == {"network", "cone", "range-sensor-layer", "tuned-cone"}
    for s in models.values():
        assert 0.0 < s.auc < 1.0
        assert s.cells == models["network"].cells
    assert models["tuned-cone"] != models["cone"]  # train's fitted parameters, not the defaults
    older = replace(model, meta={k: v for k, v in model.meta.items() if k != "tuned_cone"})
    with pytest.raises(InputError, match="tuned cone"):
        convert_logs(
            [samples / "test_drive.mcap"],
            older,
            tmp_path / "other.mcap",
            ConvertOptions(compare=("tuned-cone",)),
            force=False,
        )
