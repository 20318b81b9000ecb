"""The benchmark suite runs in quick mode and writes well-formed JSON (figures are not asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO


def test_quick_suite_writes_the_documented_json(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "benchmarks",
            "--quick",
            "--only",
            "simulate,extract",
            "--json",
            out,
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    data = json.loads(out.read_text())
    assert set(data) == {"simulate", "extract", "machine", "sonarcal_version", "quick"}
    assert data["machine"]["cores"] >= 1
    assert data["simulate"]["episodes_per_s"] > 0
    for stage in ("simulate", "extract"):
        entry = data[stage]
        assert entry["messages_per_s"] > 0
        assert entry["baseline"]["messages_per_s"] > 0
        assert entry["ratio"] == pytest.approx(
            entry["messages_per_s"] / entry["baseline"]["messages_per_s"]
        )
        assert entry["peak_rss_mb"] > 0
    assert data["extract"]["memory"]["peak_rss_mb"][1] > 0
    assert "ratio" in result.stdout


def test_an_unknown_stage_is_a_usage_error() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "benchmarks", "--only", "bogus"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2
    assert "unknown stage" in result.stderr
