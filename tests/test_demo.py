"""`sonarcal demo`: a small run of the whole workflow shows the paper's figure-4 shape and beats the
base rate (it does not beat the fitted Gaussian cone by a margin: 0.0976 against 0.0971 here); an
earlier demo's outputs are not overwritten without --force."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread

from sonarcal import load_model
from sonarcal.cli.demo import _summary, findings, held_out_findings, map_findings
from sonarcal.core import se2
from sonarcal.demo import (
    FILES,
    BundleRow,
    DemoOptions,
    DemoResult,
    bundle_profile,
    check_outdir,
    run_demo,
)
from sonarcal.errors import OutputError
from sonarcal.logs.rosio import open_log
from sonarcal.maps.mapscore import MapScores
from sonarcal.models.evaluation import Evaluation, ModelScores
from sonarcal.models.metrics import Score
from sonarcal.report.info import LogDescription, describe
from sonarcal.report.views import read_grids


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> DemoResult:
    outdir = tmp_path_factory.mktemp("demo") / "out"
    options = DemoOptions(calibration_episodes=3000, test_episodes=300, mapping_seconds=60.0)
    return run_demo(outdir, options)


def test_it_makes_every_file_it_lists(demo: DemoResult) -> None:
    assert set(demo.files) == set(FILES)
    assert sorted(p.name for p in demo.outdir.iterdir()) == sorted(FILES)
    kinds = {n: describe(demo.outdir / n).kind for n in FILES if n.endswith((".mcap", ".npz"))}
    assert kinds["calibration.mcap"] == kinds["test_drive.mcap"] == "log"
    assert kinds["mapping_drive.mcap"] == "log"
    assert kinds["calibration.npz"] == kinds["test_drive.npz"] == "samples"
    assert kinds["model.npz"] == "model"
    assert kinds["grids.mcap"] == "grids"
    assert imread(demo.outdir / "fig4.png").shape[1] > 1000
    on_disk = json.loads((demo.outdir / "evaluation.json").read_text())
    assert on_disk["models"] == demo.evaluation.models_json()


def test_the_network_beats_the_base_rate_on_the_test_drive(demo: DemoResult) -> None:
    scores = {name: s.brier for name, s in demo.evaluation.models.items()}
    assert scores["network"] < 0.95 * scores["base_rate"]
    assert scores["gaussian"] < scores["base_rate"] < scores["prior"] == 0.25
    assert demo.evaluation.n_samples == 300


def test_the_bundle_widens_with_range_and_the_free_space_is_below_the_prior(
    demo: DemoResult,
) -> None:
    """The paper's §4.5: "the increasing width of the sonar bundle at higher range measurements",
    and a free region in front of the sensor below the a-priori 0.5."""
    model = load_model(demo.outdir / "model.npz")
    near, middle, far = bundle_profile(model, (0.5, 1.0, 1.5))
    assert near.width_m < middle.width_m < far.width_m
    assert far.width_m > 1.5 * near.width_m
    for arc in (near, middle, far):
        assert arc.cone_p is not None
        assert arc.side_p is not None
        assert arc.cone_p > 1.5 * arc.side_p  # a bundle along the beam, not a ring
    for arc in (middle, far):
        assert arc.ahead_p is not None
        assert arc.ahead_p < 0.35  # well below the prior 0.5
    assert demo.bundle == bundle_profile(model)


def test_bundle_profile_measures_a_known_bundle() -> None:
    """On a model that is exactly a bundle of half-width ∝ s, the width follows s."""
    from sonarcal.core.grid import Grid

    grid = Grid()
    centres = grid.cell_centres()

    class Bundle:
        def predict(self, ranges: np.ndarray) -> np.ndarray:
            out = []
            for s in ranges:
                distance = np.hypot(centres[..., 0], centres[..., 1])
                arc = (np.abs(distance - s) < 0.2) & (np.abs(centres[..., 1]) <= 0.5 * s + 0.01)
                out.append(np.where(arc & (centres[..., 0] > 0), 0.9, 0.05))
            return np.array(out)

    model: Any = type("M", (), {"grid": grid, "predict": Bundle().predict})()
    widths = [b.width_m for b in bundle_profile(model, (0.5, 1.0, 1.5))]
    assert widths[0] < widths[1] < widths[2]
    for b in bundle_profile(model, (1.0, 1.5)):
        assert b.ahead_p == pytest.approx(0.05)
        assert b.side_p == pytest.approx(0.05)


def test_an_earlier_demo_is_kept_without_force(tmp_path: Path, invoke: Callable[..., Any]) -> None:
    (tmp_path / "model.npz").write_bytes(b"precious")
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match=r"earlier demo's outputs \(model.npz\); pass --force"):
        check_outdir(tmp_path, force=False)
    result = invoke("demo", tmp_path)
    assert result.exit_code == 1
    assert "--force" in result.stderr
    assert (tmp_path / "model.npz").read_bytes() == b"precious"
    check_outdir(tmp_path / "new", force=False)  # a folder to be made is fine
    check_outdir(tmp_path, force=True)
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is a file"):
        check_outdir(tmp_path / "file", force=True)


def test_the_cli_prints_the_table_the_files_and_what_to_open(
    tmp_path: Path, invoke: Callable[..., Any], demo: DemoResult
) -> None:
    result = invoke(
        "demo", tmp_path / "d", "--episodes", "150", "--test-episodes", "50",
        "--mapping-seconds", "10",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    for expected in (
        "evaluation on the test drive",
        "network",
        "gaussian",
        "fig4.png",
        "grids.mcap",
        "Foxglove",
        "lower than the Gaussian",
        "the paper's figure 4, ",  # either branch: this small demo's bundle may not stand out
        "maps of the mapping drive against the ground truth",
        "range-sensor-layer",
        "tuned-cone",
        "On the mapping drive's ground truth, the network's map",
    ):
        assert expected in out
    summary = json.loads(json.dumps(_summary(demo, 12.5)))  # what --json prints
    assert set(summary["evaluation"]["models"]) == {
        "network",
        "gaussian",
        "histogram",
        "base_rate",
        "prior",
    }
    assert len(summary["files"]) == len(FILES)
    assert summary["seconds"] == 12.5


def test_the_grids_file_holds_the_maps_and_the_map_figure_aligns_them(demo: DemoResult) -> None:
    info = describe(demo.outdir / "grids.mcap")
    assert isinstance(info, LogDescription)
    maps = {m.topic: m for m in info.maps}
    assert maps["/sonarcal/map"].frames == ("odom",)
    assert maps["/sonarcal/local_map"].frames == ("base_link",)
    assert maps["/sonarcal/sensor_grid"].frames == ("sonar",)
    assert maps["/sonarcal/sensor_grid"].count == demo.convert["converted"] > 500  # per reading
    assert set(demo.convert["ground_truth"]["models"]) == {
        "network", "gaussian", "cone", "range-sensor-layer", "tuned-cone",
    }  # fmt: skip
    assert maps["/ground_truth/map"].count == 1
    view = read_grids(demo.outdir / "grids.mcap")
    assert view.truth is not None
    assert view.truth_pose is not None
    assert view.maps == maps["/sonarcal/map"].count
    # the truth is placed right: the drive's first true pose lands on the odom origin ...
    with open_log(demo.outdir / "grids.mcap") as grids:
        batch = next(w for w in grids.iter_windows(["/ground_truth/pose"]) if w)[
            "/ground_truth/pose"
        ]
        first = grids.decoder("/ground_truth/pose")(batch.payload(0)).pose.position
    assert np.allclose(se2.transform_points(view.truth_pose, [first.x, first.y]), 0, atol=1e-6)
    # ... and the fused map is darker on the truth's obstacles than in its free space (the
    # network's map of this small demo is faint: it changes only the cells its readings inform)
    fused, truth = view.fused, view.truth
    rows, cols = np.nonzero(fused.data >= 0)
    centres = fused.origin[:2] + (np.column_stack([cols, rows]) + 0.5) * fused.resolution
    in_map = se2.transform_points(se2.invert(view.truth_pose), centres)
    col = np.floor((in_map[:, 0] - truth.origin[0]) / truth.resolution).astype(int)
    row = np.floor((in_map[:, 1] - truth.origin[1]) / truth.resolution).astype(int)
    inside = (row >= 0) & (row < truth.height) & (col >= 0) & (col < truth.width)
    label = truth.data[row[inside], col[inside]]
    p = fused.data[rows[inside], cols[inside]] / 100
    assert p[label == 0].mean() + 0.03 < p[label == 100].mean()
    assert demo.maps is not None
    assert demo.maps["network"].auc > 0.55


def _measured(
    network: float, widths: list[float], ahead: list[float], beam: float = 0.9
) -> DemoResult:
    """A demo result with the given network Brier (the Gaussian's is 0.2) and bundle (mean p
    ``beam`` in the beam at the first range, 0.9 at the others, 0.1 beside it)."""
    models = {"network": _scores(network), "gaussian": _scores(0.2)}
    bundle = [
        BundleRow(0.5 * (i + 1), w, cone_p=beam if i == 0 else 0.9, side_p=0.1, ahead_p=a)
        for i, (w, a) in enumerate(zip(widths, ahead, strict=True))
    ]
    return DemoResult(Path("out"), {}, Evaluation(0, 0, models, ()), bundle, {})


def _scores(brier: float, ece: float = 0.0) -> ModelScores:
    """Scores with the given Brier and ECE (the rest unused)."""
    return ModelScores(brier, 0.0, ece, Score(0, brier, 0.0, ece))


def _map(auc: float, brier: float) -> MapScores:
    """Map scores with the given AUC and Brier (the rest unused)."""
    return MapScores(auc, brier, 0.0, 0.0, 0.0, 0, 0, 0, 0)


def test_the_demo_claims_only_what_it_measured() -> None:
    won = findings(_measured(0.1, [0.3, 0.5, 0.8], [0.2, 0.1, 0.1]))
    assert won[0] == "The network's Brier score is 50% lower than the Gaussian sensor model's."
    assert won[1].startswith("As in the paper's figure 4, the bundle widens with range (0.30 m")
    lost = findings(_measured(0.25, [0.5, 0.4, 0.8], [0.2, 0.6, 0.1]))
    assert lost[0] == (
        "The network's Brier score (0.2500) is not lower than the Gaussian sensor model's "
        "(0.2000) on this test drive."
    )
    assert lost[1].startswith("Unlike the paper's figure 4, the bundle does not widen with range")
    assert "at most 0.60 against the prior 0.5" in lost[1]
    assert not any("As in the paper" in s or "% lower than" in s for s in lost)
    no_bundle = findings(_measured(0.1, [0.3, 0.5, 0.8], [0.2, 0.1, 0.1], beam=0.08))
    assert no_bundle[1] == (  # widths of an arc where the beam is darker than beside it
        "Unlike the paper's figure 4, no bundle stands above the background at 0.5 m (p 0.08 in "
        "the beam, 0.10 beside it), and the cells in front of the sensor are at most 0.20 against "
        "the prior 0.5."
    )


def test_the_map_claim_needs_the_best_auc_and_the_best_brier() -> None:
    def maps(auc: float, brier: float) -> dict[str, MapScores]:
        return {
            "network": _map(auc, brier),
            "cone": _map(0.85, 0.20),
            "tuned-cone": _map(0.88, 0.15),
        }

    (won,) = map_findings(maps(0.90, 0.14))
    assert won == (
        "On the mapping drive's ground truth, the network's map is better than every other "
        "model's in AUC and in Brier: AUC 0.900 and Brier 0.140; the best of the others: "
        "tuned-cone AUC 0.880, tuned-cone Brier 0.150."
    )
    (half,) = map_findings(maps(0.90, 0.16))
    assert "is the best in AUC only" in half
    (lost,) = map_findings(maps(0.86, 0.16))
    assert "is not better than every other model's: AUC 0.860" in lost
    assert map_findings({"network": _map(0.9, 0.1)}) == []


def test_the_held_out_sentence_names_the_best_baseline_and_says_which_is_lower() -> None:
    scores = {
        "network": _scores(0.044, 0.010),
        "gaussian": _scores(0.045, 0.009),
        "histogram": _scores(0.050, 0.028),
        "prior": _scores(0.25, 0.44),
    }
    (below,) = held_out_findings(scores)
    assert below == (
        "On held-out calibration samples (train's test part) the network's Brier score 0.0440 "
        "(ECE 0.010) is below the best baseline's, gaussian 0.0450 (ECE 0.009)."
    )
    scores["network"] = _scores(0.046, 0.010)
    assert "is not below the best baseline's, gaussian" in held_out_findings(scores)[0]
    assert held_out_findings({}) == []


def test_the_demo_reports_its_held_out_scores(demo: DemoResult) -> None:
    assert set(demo.held_out) >= {"network", "gaussian", "histogram", "base_rate", "prior"}
    assert any(s.startswith("On held-out calibration samples") for s in findings(demo))
