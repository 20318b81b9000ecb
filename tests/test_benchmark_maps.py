"""The map benchmark at a tiny size: its structure, not its figures."""

from __future__ import annotations

import math

import numpy as np

from benchmarks.drivemaps import Drive, Fusing, evidence_per_transducer
from benchmarks.maps import Sizes, run, summarise
from sonarcal.core.grid import Grid
from sonarcal.maps.truth import TruthMap

MODELS = {
    "network",
    "network-plain",
    "network-beam",
    "tuned-cone",
    "gaussian",
    "cone",
    "range-sensor-layer",
    "map-tuned-cone",
}

RING_MODELS = {
    "ring-network",
    "ring-network-tempered",
    "ring-per-sensor",
    "ring-tuned-cone",
    "gaussian",
    "cone",
    "range-sensor-layer",
    "map-tuned-cone",
}


def test_a_tiny_benchmark_has_the_documented_structure() -> None:
    sizes = Sizes(
        calibration_episodes=300,
        drive_seconds=4.0,
        seeds=(1,),
        tuning_drives=1,
        tuning_sweeps=1,
        worlds=("office", "specular-corridor"),
    )
    result = run(sizes=sizes)
    runs = result["runs"]
    assert len(runs) == 2 * 2 * 1  # worlds × odometry × seeds
    assert {(r["world"], r["odometry"]) for r in runs} == {
        (w, o) for w in sizes.worlds for o in ("exact", "default")
    }
    for r in runs:
        assert set(r["models"]) == MODELS
        assert r["readings"] == 40
        for s in r["models"].values():
            assert 0.0 <= s["brier"] <= 1.0
            assert math.isnan(s["auc"]) or 0.0 <= s["auc"] <= 1.0
    assert 0.0 <= result["learned_wins_auc"] <= 1.0
    assert 0.0 <= result["learned_wins_brier"] <= 1.0
    assert set(result["median_auc"]) == MODELS
    assert set(result["per_world"]) == {
        f"{w}/{o}" for w in sizes.worlds for o in ("exact", "default")
    }
    assert result["map_tuned_cone"]["p_free"] in (0.3, 0.4, 0.45)
    assert 0.0 < result["tuned_cone"]["p_free"] < 0.5 < result["tuned_cone"]["p_occ"] < 1.0
    assert set(result["wins_by_learned_model"]) == {
        "network",
        "network-plain",
        "network-beam",
        "tuned-cone",
    }
    stored = result["beam_fusion"]["stored"]
    assert (stored["temper"], stored["no_echo"], stored["bin_width"]) == (1.0, False, 0.1)
    assert result["beam_fusion"]["calibration_choice"]["temper"] in (1.0, 0.5, 0.3, 0.1)
    ring = result["ring"]
    assert (ring["name"], ring["transducers"]) == ("pioneer3dx-front", 8)
    assert ring["calibration_samples"] == 300 * 8  # every transducer read at each episode
    assert len(ring["runs"]) == len(runs)
    for r, single in zip(ring["runs"], runs, strict=True):
        assert (r["world"], r["seed"], r["odometry"]) == (
            single["world"],
            single["seed"],
            single["odometry"],
        )
        assert r["readings"] == 100  # 4 s at 25 Hz, against the one sonar's 40 at 10 Hz
        assert set(r["models"]) == RING_MODELS
        assert r["single"] == single["models"]["network-beam"]
    for key in ("ring_beats_single", "per_sensor_beats_pooled"):
        assert 0.0 <= ring[key]["auc"] <= 1.0
    assert ring["temper"]["calibration_choice"] in (1.0, 0.5, 0.3, 0.1)
    assert ring["policies"]["ring-network"]["temper"] == 1 / 8  # eight transducers pooled
    assert [p["temper"] for p in ring["policies"]["ring-per-sensor"]] == [1.0] * 8  # one each


def test_wins_need_every_other_model_beaten() -> None:
    def run_of(net: float, other: float) -> dict:
        return {
            "world": "w",
            "odometry": "exact",
            "models": {
                "network-beam": {"auc": net, "brier": 0.1},
                "cone": {"auc": other, "brier": 0.2},
            },
        }

    summary = summarise([run_of(0.9, 0.8), run_of(0.7, 0.8), run_of(0.8, 0.8)])
    assert summary["learned_wins_auc"] == 1 / 3  # a tie is not a win
    assert summary["learned_wins_brier"] == 1.0
    assert summary["median_auc"] == {"network-beam": 0.8, "cone": 0.8}


class _Constant:
    def __init__(self, p: float, cells: int) -> None:
        self.p, self.cells = p, cells

    def predict(self, ranges: np.ndarray) -> np.ndarray:
        return np.full((ranges.shape[0], self.cells, self.cells), self.p)


def test_per_transducer_evidence_takes_each_readings_own_model() -> None:
    grid = Grid(cells=4, resolution=0.25)
    truth = TruthMap(np.zeros((4, 4), dtype=np.int8), np.zeros(3), 0.25)
    drive = Drive(
        np.array([1.0, 2.0, 1.5, 3.0]),
        np.zeros((4, 3)),
        truth,
        np.zeros(3),
        0.5,
        np.array([0, 1, 0, 1]),
    )
    plain = Fusing(base_rate=False)
    lo = evidence_per_transducer(
        [(_Constant(0.8, 4), plain), (_Constant(0.3, 4), plain)], drive, grid
    )
    np.testing.assert_allclose(lo[[0, 2]], math.log(0.8 / 0.2))
    np.testing.assert_allclose(lo[[1, 3]], math.log(0.3 / 0.7))
