"""The map benchmark at a tiny size: its structure, not its figures."""

from __future__ import annotations

import math

from benchmarks.maps import Sizes, run, summarise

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
