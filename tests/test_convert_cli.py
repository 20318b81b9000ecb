"""`sonarcal convert` as a user runs it: the real subprocess, its summary and its clean errors."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sonarcal.core.npzfile import read_npz
from sonarcal.models.modelfile import load_model, save_model
from sonarcal.models.support import FusionPolicy
from tests.conftest import assert_clean_error, run_sonarcal
from tests.convert_support import grid_value, known_grid_model, read_messages, write_log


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
        "--save-model", adapted, "--map-cells", "32", "--json",
        "--compare", "gaussian,histogram", "--compare", "gaussian",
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
    arrays, meta = read_npz(npz, kind="maps", max_version=1)
    assert arrays["local_logodds"].shape == (32, 32)
    assert meta["options"]["compare"] == ["gaussian", "histogram"]  # as plot takes them
    assert load_model(adapted).meta["adaptation"][0]["readings"] == 20
    assert "warning" not in result.stderr


def test_the_summary_table(inputs: tuple[Path, Path], tmp_path: Path) -> None:
    log, model = inputs
    result = run_sonarcal("convert", log, "--model", model, "-o", tmp_path / "g.mcap")
    assert result.returncode == 0, result.stderr
    assert "readings converted" in result.stdout
    assert "dropped: NaN" in result.stdout
    assert "odom maps written" in result.stdout


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--adapt-learning-rate", "0.5"),
        ("--adapt-min-confidence", "0.9"),
        ("--adapt-min-observations", "5"),
        ("--save-model", "m2.npz"),
    ],
)
def test_an_adaptation_flag_without_adapt_is_a_usage_error(
    inputs: tuple[Path, Path], tmp_path: Path, flag: str, value: str
) -> None:
    """--adapt-learning-rate without --adapt used to be ignored without a word."""
    log, model = inputs
    result = run_sonarcal("convert", log, "--model", model, "-o", tmp_path / "g.mcap", flag, value)
    assert result.returncode == 2
    assert f"Invalid value for {flag}: needs --adapt" in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_an_unknown_compared_model_is_a_usage_error(
    inputs: tuple[Path, Path], tmp_path: Path
) -> None:
    log, model = inputs
    out = tmp_path / "g.mcap"
    result = run_sonarcal(
        "convert", log, "--model", model, "-o", out, "--compare", "gaussian,elfes"
    )
    assert result.returncode == 2
    assert "Invalid value for --compare: unknown 'elfes': choose from gaussian," in result.stderr
    assert not out.exists()


def test_clean_errors_and_no_partial_output(inputs: tuple[Path, Path], tmp_path: Path) -> None:
    log, model = inputs
    out = tmp_path / "g.mcap"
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


def test_the_fusion_policy_masks_tempers_and_can_be_turned_off(tmp_path: Path) -> None:
    grid = np.full((4, 4), 0.5)
    grid[1, 3], grid[2, 2] = 0.9, 0.2  # A and B of tests/test_convert_fusion.py
    plain_model, reading = known_grid_model(grid)
    mask = np.zeros((4, 4), bool)
    mask[1, 3] = True  # only A may change the map
    policy = FusionPolicy(mask, temper=0.5, no_echo=True, novelty_window=0)
    save_model(tmp_path / "model.npz", replace(plain_model, fusion=policy), force=False)
    log = write_log(
        tmp_path / "in.mcap",
        odometry=[(0.0, 0.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0)],
        readings=[(1.0, reading)],
    )

    def final_map(*flags: str) -> tuple[dict, Any]:
        out = tmp_path / f"g{len(list(tmp_path.glob('g*.mcap')))}.mcap"
        result = run_sonarcal(
            "convert", log, "--model", tmp_path / "model.npz", "-o", out, "--json",
            "--reading-prior", "0.5", *flags,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
        return json.loads(result.stdout), read_messages(out)["/sonarcal/map"][-1][1]

    def pct(lo: float) -> int:
        return round(100.0 / (1.0 + math.exp(-lo)))

    a, b = (0.25 + 0.375, -0.125), (0.25 + 0.125, 0.125)  # the cells in odom (mount 0.25 m)
    summary, fused = final_map()
    assert summary["fusion"] == {
        "policy": "model", "temper": 0.5, "no_echo": True, "bin_width": 0.1,
        "novelty_window": 0, "mask_cells": 1,
    }  # fmt: skip
    assert grid_value(fused, *a) == pct(0.5 * math.log(9.0))  # A, tempered
    assert grid_value(fused, *b) == 50  # B is outside the mask
    _, tempered = final_map("--temper", "0.25")
    assert grid_value(tempered, *a) == pct(0.25 * math.log(9.0))
    summary, plain = final_map("--fusion", "plain")
    assert summary["fusion"] == {"policy": "plain"}
    assert (grid_value(plain, *a), grid_value(plain, *b)) == (90, 20)
    adapted = tmp_path / "adapted.npz"
    summary, _ = final_map("--adapt", "--save-model", str(adapted))
    kept = load_model(adapted).fusion  # the adapted model maps as the one it came from
    assert kept is not None
    np.testing.assert_array_equal(kept.mask, policy.mask)
    assert replace(kept, mask=mask) == replace(policy, mask=mask)
    save_model(tmp_path / "old.npz", replace(plain_model, fusion=None), force=False)
    result = run_sonarcal(
        "convert", log, "--model", tmp_path / "old.npz", "-o", tmp_path / "o.mcap"
    )
    assert result.returncode == 0, result.stderr
    assert "records no fusion policy" in result.stderr
    bad = run_sonarcal(
        "convert",
        log,
        "--model",
        tmp_path / "model.npz",
        "-o",
        tmp_path / "x.mcap",
        "--temper",
        "0",
    )
    assert bad.returncode == 2  # (0, 1]: no evidence at all is a usage error
    assert "Invalid value for '--temper': 0 is not in the range 0.0<x<=1.0" in bad.stderr


def test_another_sensor_model_makes_the_grids(inputs: tuple[Path, Path], tmp_path: Path) -> None:
    log, model = inputs
    out = tmp_path / "h.mcap"
    result = run_sonarcal(
        "convert", log, "--model", model, "-o", out, "--sensor-model", "histogram", "--json"
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["sensor_model"] == "histogram"
    grids = read_messages(out)["/sonarcal/sensor_grid"]
    assert {v for _, m in grids for v in m.data} == {30}  # the histogram's 0.3 everywhere
    no_cone = run_sonarcal(
        "convert", log, "--model", model, "-o", tmp_path / "c.mcap", "--sensor-model", "tuned-cone"
    )
    assert "holds no tuned cone" in assert_clean_error(no_cone)
    adapting = run_sonarcal(
        "convert", log, "--model", model, "-o", tmp_path / "a.mcap", "--sensor-model", "cone",
        "--adapt",
    )  # fmt: skip
    assert adapting.returncode == 2  # flags that contradict each other: a usage error
    assert "Invalid value for --adapt: adapts one network" in adapting.stderr
    for flags in (("--fusion", "plain"), ("--sensor-model", "cone")):  # nothing to temper
        tempered = run_sonarcal(
            "convert", log, "--model", model, "-o", tmp_path / "a.mcap", "--temper", "0.5", *flags
        )
        assert tempered.returncode == 2
        assert "Invalid value for --temper: tempers the model file's fusion policy" in (
            tempered.stderr
        )
    assert not any(tmp_path.glob("[ca].mcap"))
    compared = run_sonarcal(  # a classical map beside a learned one it tempers: allowed
        "convert", log, "--model", model, "-o", tmp_path / "t.mcap", "--temper", "0.5",
        "--sensor-model", "cone", "--compare", "gaussian",
    )  # fmt: skip
    assert compared.returncode == 0, compared.stderr
