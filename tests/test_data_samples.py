"""`data_samples/`: the commands in its README regenerate its files byte for byte."""

from __future__ import annotations

import re
import shlex
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import REPO, assert_same_bytes

SAMPLES = REPO / "data_samples"


def _commands() -> list[list[str]]:
    readme = (SAMPLES / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", readme, flags=re.S)
    return [
        shlex.split(line)[1:]
        for block in blocks
        for line in block.replace("\\\n", " ").splitlines()
        if line.startswith("sonarcal ")
    ]


def _output(args: list[str]) -> str:
    return args[args.index("-o") + 1]


def test_the_readme_lists_every_file_and_only_those() -> None:
    made = {Path(_output(args)).name for args in _commands()}
    present = {p.name for p in SAMPLES.iterdir() if p.name != "README.md"}
    assert made == present
    table = (SAMPLES / "README.md").read_text()
    assert all(f"`{name}`" in table for name in made)


def test_the_log_is_small() -> None:
    for path in SAMPLES.glob("*.mcap"):
        assert path.stat().st_size < 2_000_000, path


def test_regenerating_gives_the_same_bytes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, invoke: Callable[..., Any]
) -> None:
    (tmp_path / "sonarcal").symlink_to(REPO / "sonarcal")  # package data, by the same path
    (tmp_path / "data_samples").mkdir()
    monkeypatch.chdir(tmp_path)
    for args in _commands():
        result = invoke(*args)
        assert result.exit_code == 0, (args, result.stdout, result.stderr)
        output = _output(args)
        assert_same_bytes(tmp_path / output, REPO / output)
