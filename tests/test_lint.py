"""The project's own checks: ruff (lint and format) and mypy report nothing, and the lowest
versions CI tests are the lower bounds pyproject.toml states."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from packaging.version import Version

from tests.conftest import REPO


@pytest.mark.parametrize(
    "command",
    [
        ["ruff", "check", "--no-cache", "."],
        ["ruff", "format", "--check", "--no-cache", "."],
        ["mypy"],
    ],
    ids=["ruff-check", "ruff-format", "mypy"],
)
def test_the_checker_finds_nothing(command: list[str]) -> None:
    if command[0] == "mypy" and int(np.__version__.split(".")[0]) < 2:
        pytest.skip(
            f"types are checked against numpy >= 2's stubs; numpy {np.__version__}'s lack the "
            "generic parameters the code states"
        )
    result = subprocess.run(
        [sys.executable, "-m", *command],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def _lower_bounds() -> dict[str, str]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    requirements = [*project["dependencies"], *project["optional-dependencies"]["test"]]
    bounds = {}
    for requirement in requirements:
        match = re.fullmatch(r"([A-Za-z0-9_.\-]+)\s*(>=|==)\s*([0-9][^,;\s]*)", requirement)
        assert match, f"{requirement!r} states no lower bound"
        bounds[match[1].lower()] = match[3]
    return bounds


def test_the_lowest_versions_ci_installs_are_pyprojects_lower_bounds() -> None:
    pins = dict(
        line.split("==")
        for line in (REPO / ".ci" / "lowest.txt").read_text().splitlines()
        if line and not line.startswith("#")
    )
    bounds = _lower_bounds()
    exact = {"ruff", "mypy"}  # pinned: their findings change from version to version
    assert {name.lower(): Version(v) for name, v in pins.items()} == {
        name: Version(v) for name, v in bounds.items() if name not in exact
    }
