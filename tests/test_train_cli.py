"""`sonarcal train` and `sonarcal evaluate` through the real CLI, as a user runs them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sonarcal import Grid, load_model
from sonarcal.cli._app import _jsonable
from sonarcal.core.npzfile import write_npz
from sonarcal.core.samples import Samples, load_samples, save_samples
from sonarcal.models.evaluation import evaluate_model
from sonarcal.models.synthetic import synthetic_samples
from tests.conftest import assert_clean_error, run_sonarcal

MODELS = ["network", "gaussian", "histogram", "base_rate", "prior"]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("cli")
    paths = {name: folder / f"{name}.npz" for name in ("train", "test", "other_grid", "empty")}
    grid = Grid(8, 0.5)  # the default grid's 4 m with four times fewer outputs: faster
    for name, n, seed in (("train", 4000, 0), ("test", 1000, 1)):
        samples = synthetic_samples(n, rng=np.random.default_rng(seed), grid=grid)
        save_samples(paths[name], samples, meta={}, force=False)
    other = synthetic_samples(200, rng=np.random.default_rng(2), grid=Grid(16, 0.25))
    save_samples(paths["other_grid"], other, meta={}, force=False)
    base = synthetic_samples(50, rng=np.random.default_rng(3), grid=grid)
    empty = Samples(base.ranges, np.full_like(base.labels, -1), base.stamps, base.grid, base.sensor)
    save_samples(paths["empty"], empty, meta={}, force=False)
    paths["model"] = folder / "model.npz"
    result = run_sonarcal("train", paths["train"], "-o", paths["model"])
    assert result.returncode == 0, result.stderr
    paths["train_stdout"] = folder / "train_stdout.txt"
    paths["train_stdout"].write_text(result.stdout)
    return paths


def test_train_writes_a_model_and_prints_a_summary(files: dict[str, Path]) -> None:
    out = files["train_stdout"].read_text()
    for expected in (
        "best validation loss",
        "2,560 / 640 / 800",
        "fast, 20 hidden units",
        "the test part, held out from every fit and choice",
        "test network",
        "test base_rate",
        "in beam: Brier 0.",
    ):
        assert expected in out
    model = load_model(files["model"])
    assert model.predict(np.array([1.0])).shape == (1, 8, 8)
    assert len(model.meta["samples_sha256"]) == 64


def test_train_json_and_refusing_an_existing_output(files: dict[str, Path], tmp_path: Path) -> None:
    target = tmp_path / "m.npz"
    target.write_bytes(b"precious")
    refused = run_sonarcal("train", files["train"], "-o", target)
    assert "--force" in assert_clean_error(refused)
    assert target.read_bytes() == b"precious"
    result = run_sonarcal(
        "train",
        files["train"],
        "-o",
        target,
        "--force",
        "--json",
        "--optimizer",
        "delta",
        "--epochs",
        "2",
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["optimizer"] == "delta"
    assert summary["steps"] <= 2
    assert set(summary["validation"]) == set(summary["test"]) == set(MODELS)
    assert summary["n_train"] + summary["n_validation"] + summary["n_test"] == 4000
    assert summary["n_samples"] == 4000
    assert load_model(target).meta["network"]["hyper_parameters"]["optimizer"] == "delta"


def test_evaluate_prints_the_table(files: dict[str, Path]) -> None:
    result = run_sonarcal("evaluate", files["model"], files["test"])
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    for name in MODELS:
        assert any(line.split("│")[1:2] and line.split("│")[1].strip() == name for line in lines), (
            name
        )
    for title in (
        "in the beam (cells in the sensor's field of view)",
        "Brier per range bin",
        "log-loss per range bin",
        "ECE per range bin",
    ):
        assert title in result.stdout
    assert "no echo" in result.stdout
    assert "too close" in result.stdout


def test_evaluate_json_has_exactly_the_spec_keys(files: dict[str, Path]) -> None:
    result = run_sonarcal("evaluate", files["model"], files["test"], "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert set(report) == {"n_samples", "n_labels", "models", "per_range_bin"}
    assert list(report["models"]) == MODELS
    for scores in report["models"].values():
        assert set(scores) == {"brier", "log_loss", "ece", "in_beam"}
        assert set(scores["in_beam"]) == {"brier", "log_loss", "ece", "n_labels"}
        assert 0 < scores["in_beam"]["n_labels"] < report["n_labels"]
    assert report["n_samples"] == 1000
    assert report["models"]["prior"]["brier"] == pytest.approx(0.25)
    assert report["models"]["network"]["brier"] < report["models"]["prior"]["brier"]


def test_evaluate_json_is_the_evaluations_to_json(files: dict[str, Path]) -> None:
    """``evaluate --json`` prints the very object the text tables render (issue 15)."""
    result = run_sonarcal("evaluate", files["model"], files["test"], "--json")
    assert result.returncode == 0, result.stderr
    report = evaluate_model(load_model(files["model"]), load_samples(files["test"]))
    assert result.stdout == json.dumps(_jsonable(report.to_json())) + "\n"


def test_clean_errors(files: dict[str, Path], tmp_path: Path) -> None:
    missing = tmp_path / "nope.npz"
    assert "does not exist" in assert_clean_error(
        run_sonarcal("train", missing, "-o", tmp_path / "m.npz")
    )
    assert "does not exist" in assert_clean_error(run_sonarcal("evaluate", missing, files["test"]))
    assert "grid" in assert_clean_error(
        run_sonarcal("evaluate", files["model"], files["other_grid"])
    )
    assert "no labelled cells" in assert_clean_error(
        run_sonarcal("train", files["empty"], "-o", tmp_path / "e.npz")
    )
    assert "not a sonarcal model file" in assert_clean_error(
        run_sonarcal("evaluate", files["test"], files["test"])
    )
    for inputs in ([files["model"]], [files["train"], files["model"]]):
        error = assert_clean_error(run_sonarcal("train", *inputs, "-o", tmp_path / "m.npz"))
        told = "is a sonarcal model file; train takes samples or statistics files"
        assert f"{files['model']} {told}" in error
    with np.load(files["model"], allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files if name != "meta"}
        meta = json.loads(str(archive["meta"]))
    write_npz(tmp_path / "newer.npz", arrays, {**meta, "format_version": 99}, force=False)
    assert "newer" in assert_clean_error(
        run_sonarcal("evaluate", tmp_path / "newer.npz", files["test"])
    )
    np.savez(
        tmp_path / "pickled.npz",
        meta=np.array(json.dumps(meta)),
        network_weights=np.array([{"code": 1}], dtype=object),
    )
    assert "object array" in assert_clean_error(
        run_sonarcal("evaluate", tmp_path / "pickled.npz", files["test"])
    )
    few = run_sonarcal("train", files["train"], "-o", tmp_path / "h.npz", "--hidden", "2")
    assert few.returncode == 2  # a usage error, like too many units (tests/test_cli_inputs.py)
    assert "Invalid value for '--hidden'" in few.stderr
    assert not (tmp_path / "h.npz").exists()
    assert "--test-fraction" in assert_clean_error(
        run_sonarcal("train", files["train"], "-o", tmp_path / "t.npz", "--test-fraction", "1")
    )
    usage = run_sonarcal("train", files["train"], "-o", tmp_path / "x.npz", "--optimizer", "adam")
    assert usage.returncode == 2
    step = run_sonarcal("train", files["train"], "-o", tmp_path / "x.npz", "--learning-rate", "0.9")
    assert step.returncode == 2  # fast would ignore it (and record it as used)
    assert "Invalid value for --learning-rate: is the delta rule's step" in step.stderr
    assert not (tmp_path / "x.npz").exists()


def test_per_sensor_on_one_sensors_samples_says_it_does_not_apply(
    files: dict[str, Path], tmp_path: Path
) -> None:
    result = run_sonarcal("train", files["train"], "-o", tmp_path / "p.npz", "--per-sensor")
    error = assert_clean_error(result)
    assert "holds one sensor's samples" in error
    assert "train it without --per-sensor" in error
    assert "extract it again" not in error
    assert list(tmp_path.iterdir()) == []
