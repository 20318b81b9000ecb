"""What every command does with bad flag values and inputs: a usage error or one ``error:`` line."""

from __future__ import annotations

from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

from sonarcal.cli import app
from tests.conftest import run_sonarcal


def _options() -> list[tuple[str, str, str]]:
    """(command, flag, how the help shows it) of every option of every command, from the app."""
    group = typer.main.get_command(app)
    root = group.make_context("sonarcal", [], resilient_parsing=True)
    found = []
    for name, command in group.commands.items():  # type: ignore[attr-defined]
        ctx = command.make_context(name, [], parent=root, resilient_parsing=True)
        for param in command.get_params(ctx):
            record = param.get_help_record(ctx)
            if param.param_type_name == "option" and record:
                found.append((name, max(param.opts, key=len), record[0]))
    return sorted(found)


FLOAT_FLAGS = [(name, flag) for name, flag, shown in _options() if "float" in shown.lower()]
SEED_FLAGS = [(name, flag) for name, flag, _ in _options() if flag == "--seed"]


def test_the_float_flags_are_found() -> None:
    assert ("extract", "--max-gap") in FLOAT_FLAGS
    assert ("plot", "--width") in FLOAT_FLAGS
    assert len(FLOAT_FLAGS) >= 16
    assert SEED_FLAGS == [("simulate", "--seed"), ("train", "--seed")]


@pytest.mark.parametrize(("command", "flag"), FLOAT_FLAGS)
@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "1e400"])
def test_every_float_flag_takes_finite_numbers_only(command: str, flag: str, value: str) -> None:
    result = CliRunner().invoke(app, [command, flag, value])
    assert result.exit_code == 2, result.output
    assert f"'{flag}': must be a finite number, got '{value}'" in result.output


@pytest.mark.parametrize("command", ["extract", "convert"])
def test_max_gap_inf_and_zero_are_usage_errors_before_any_work(
    command: str, tmp_path: Path
) -> None:
    """They used to run the whole extraction and crash writing the output (inf), or differ."""
    model = ["--model", tmp_path / "m.npz"] if command == "convert" else []
    for value, message in [
        ("inf", "must be a finite number, got 'inf'"),
        ("0", "0 is not in the range x>=0.001"),
    ]:
        result = run_sonarcal(
            command, tmp_path / "log.mcap", *model, "-o", tmp_path / "out", "--max-gap", value
        )
        assert result.returncode == 2
        assert "Traceback" not in result.stderr
        assert f"Invalid value for '--max-gap': {message}" in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_bounded_float_flag_names_its_range() -> None:
    nan = CliRunner().invoke(app, ["convert", "--temper", "nan"])
    assert "must be a finite number, got 'nan'" in nan.output  # not "greater than or equal"
    above = CliRunner().invoke(app, ["convert", "--temper", "1.5"])
    assert above.exit_code == 2
    assert "1.5 is not in the range 0.0<=x<=1.0" in above.output
    word = CliRunner().invoke(app, ["plot", "--width", "wide"])
    assert word.exit_code == 2
    assert "must be a number, got 'wide'" in word.output


@pytest.mark.parametrize(("command", "flag"), SEED_FLAGS)
def test_every_seed_is_at_least_0(command: str, flag: str) -> None:
    """train took -1: numpy refused it only with --optimizer delta, in a traceback."""
    result = CliRunner().invoke(app, [command, flag, "-1"])
    assert result.exit_code == 2, result.output
    assert f"Invalid value for '{flag}'" in result.output


@pytest.mark.parametrize("hidden", ["3", "257", "100000"])
def test_train_hidden_is_bounded(hidden: str, tmp_path: Path) -> None:
    """100000 units asked for a 37 GiB array after loading the samples."""
    result = run_sonarcal("train", tmp_path / "s.npz", "-o", tmp_path / "m.npz", "--hidden", hidden)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "Invalid value for '--hidden'" in result.stderr
