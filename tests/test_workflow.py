"""The recorded-log workflow end to end through the real CLI: simulate → extract → train → evaluate.

On a held-out log from another seed, the learned network must beat the 0.5 prior everywhere and
the base rate (what is known without the sonar) in the beam, and be calibrated. It need not beat
the fitted Gaussian cone: on these simulated logs it does not (Brier 0.062 against 0.058).
"""

from __future__ import annotations

import json
from pathlib import Path

from tests.conftest import run_sonarcal


def _ok(*args: object) -> dict:
    result = run_sonarcal(*args, "--json")  # type: ignore[arg-type]
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_network_beats_the_prior_and_in_the_beam_the_base_rate_on_a_held_out_log(
    tmp_path: Path,
) -> None:
    _ok("simulate", "-o", tmp_path / "cal.mcap", "--episodes", 1500, "--seed", 1)
    _ok("simulate", "-o", tmp_path / "test.mcap", "--episodes", 500, "--seed", 2)
    _ok("extract", tmp_path / "cal.mcap", "-o", tmp_path / "cal.npz")
    held_out = _ok("extract", tmp_path / "test.mcap", "-o", tmp_path / "test.npz")
    _ok("train", tmp_path / "cal.npz", "-o", tmp_path / "model.npz")
    report = _ok("evaluate", tmp_path / "model.npz", tmp_path / "test.npz")
    assert report["n_samples"] == held_out["samples"] == 500
    assert report["n_labels"] == held_out["free_labels"] + held_out["hit_labels"]
    models = report["models"]
    brier = {name: scores["brier"] for name, scores in models.items()}
    beam = {name: scores["in_beam"]["brier"] for name, scores in models.items()}
    assert brier["prior"] == beam["prior"] == 0.25
    assert brier["network"] < 0.5 * brier["prior"]
    assert beam["network"] < 0.8 * beam["base_rate"]  # clearly, not by a hair
    assert beam["gaussian"] < beam["base_rate"]  # the refitted cone is a cone
    assert models["network"]["ece"] < 0.05  # and calibrated
