"""Shared test helpers: running the real CLI in a subprocess and through typer's CliRunner."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sonarcal.cli import app

REPO = Path(__file__).resolve().parents[1]


def run_sonarcal(
    *args: str | Path, cwd: Path | None = None, prefix: Sequence[str] = ()
) -> subprocess.CompletedProcess[str]:
    """Run ``python -m sonarcal ARGS`` as a user would (under the command ``prefix``, if given),
    capturing text output."""
    env = {**os.environ, "COLUMNS": "160", "NO_COLOR": "1"}
    return subprocess.run(
        [*prefix, sys.executable, "-m", "sonarcal", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=600,
        check=False,
    )


@pytest.fixture
def cli() -> Callable[..., subprocess.CompletedProcess[str]]:
    """The real CLI in a subprocess."""
    return run_sonarcal


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


@pytest.fixture
def invoke(runner: CliRunner) -> Callable[..., object]:
    """Invoke the typer app in-process; returns the click Result."""

    def _invoke(*args: str | Path) -> object:
        return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)

    return _invoke


def assert_clean_error(result: subprocess.CompletedProcess[str], *, code: int = 1) -> str:
    """An error a user can read: the exit code, one ``error:`` line, and no traceback."""
    assert result.returncode == code, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr + result.stdout
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, result.stderr
    return errors[0]


def assert_same_bytes(made: Path, expected: Path) -> None:
    """Two files hold the same bytes, compared by digest.

    Comparing the bytes themselves would have pytest diff megabytes on a failure, which with
    ``CI`` set (no truncation) takes hours.
    """

    def digest(path: Path) -> str:
        return hashlib.sha256(path.read_bytes()).hexdigest()

    assert digest(made) == digest(expected), (
        f"{made} ({made.stat().st_size} B) differs from {expected} ({expected.stat().st_size} B)"
    )
