"""`sonarcal convert` as a user runs it: the real subprocess, its summary and its clean errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sonarcal.core.npzfile import read_npz
from sonarcal.models.modelfile import load_model, save_model
from tests.conftest import assert_clean_error, run_sonarcal
from tests.convert_support import known_grid_model, read_messages, write_log


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("cli")
    grid = np.full((4, 4), 0.5)
    grid[1, 3] = 0.9
    model, reading = known_grid_model(grid)
    save_model(folder / "model.npz", model, force=False)
    odometry = [(t, 0.1 * t, 0.0, 0.05 * t) for t in np.arange(0.0, 10.01, 0.5)]
    readings = [(t, reading) for t in np.arange(0.25, 10.0, 0.5)] + [(3.1, float("nan"))]
    log = write_log(folder / "drive.mcap", odometry=odometry, readings=sorted(readings))
    return log, folder / "model.npz"


def test_convert_writes_grids_npz_and_an_adapted_model(
    inputs: tuple[Path, Path], tmp_path: Path
) -> None:
    log, model = inputs
    out, npz, adapted = tmp_path / "grids.mcap", tmp_path / "maps.npz", tmp_path / "adapted.npz"
    result = run_sonarcal(
        "convert", log, "--model", model, "-o", out, "--npz", npz, "--adapt",
        "--save-model", adapted, "--map-cells", "32", "--compare", "gaussian", "--json",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["readings"] == 21
    assert summary["converted"] == 20
    assert summary["dropped"]["nan"] == 1
    assert summary["messages"]["/sonarcal/local_map"] == 20
    assert summary["maps_written"] >= 10  # readings 0.5 s apart: about every second, and the last
    assert summary["ground_truth"] is None  # not a simulated log
    assert summary["adaptation"]["readings"] == 20
    assert summary["saved_model"] == str(adapted)
    messages = read_messages(out)
    assert messages["/sonarcal/local_map"][0][1].info.width == 32
    arrays, _ = read_npz(npz, kind="maps", max_version=1)
    assert arrays["local_logodds"].shape == (32, 32)
    assert load_model(adapted).meta["adaptation"][0]["readings"] == 20
    assert "warning" not in result.stderr


def test_the_summary_table(inputs: tuple[Path, Path], tmp_path: Path) -> None:
    log, model = inputs
    result = run_sonarcal("convert", log, "--model", model, "-o", tmp_path / "g.mcap")
    assert result.returncode == 0, result.stderr
    assert "readings converted" in result.stdout
    assert "dropped: NaN" in result.stdout
    assert "odom maps written" in result.stdout


def test_clean_errors_and_no_partial_output(inputs: tuple[Path, Path], tmp_path: Path) -> None:
    log, model = inputs
    out = tmp_path / "g.mcap"
    usage = run_sonarcal(
        "convert", log, "--model", model, "-o", out, "--save-model", tmp_path / "m.npz"
    )
    assert usage.returncode == 2
    assert "--adapt" in usage.stderr
    missing = run_sonarcal("convert", log, "--model", model, "-o", out, "--range-topic", "/nope")
    message = assert_clean_error(missing)
    assert "/nope" in message
    assert "/sonar/range" in message
    not_a_model = run_sonarcal("convert", log, "--model", log, "-o", out)
    assert "not a readable .npz" in assert_clean_error(not_a_model)
    assert list(tmp_path.iterdir()) == []  # nothing written, no temporary files left
    out.write_bytes(b"keep")
    exists = run_sonarcal("convert", log, "--model", model, "-o", out)
    assert "--force" in assert_clean_error(exists)
    assert out.read_bytes() == b"keep"
    not_a_log = tmp_path / "notes.txt"
    not_a_log.write_text("hello")
    bad = run_sonarcal("convert", not_a_log, "--model", model, "-o", tmp_path / "h.mcap")
    assert_clean_error(bad)
    assert not (tmp_path / "h.mcap").exists()
