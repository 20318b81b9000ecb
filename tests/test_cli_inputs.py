"""What every command does with bad flag values and inputs: a usage error or one ``error:`` line."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import typer.main
from typer.testing import CliRunner

from sonarcal.cli import app
from sonarcal.models.modelfile import save_model
from tests.conftest import assert_clean_error, run_sonarcal
from tests.convert_support import known_grid_model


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
    assert "1.5 is not in the range 0.0<x<=1.0" in above.output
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


def _unable_to_read_everything() -> list[str]:
    """A command prefix under which a chmod-000 file cannot be read: root drops the capabilities
    that let it read anything (skipped where it cannot)."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("root reads chmod-000 files and setpriv, to drop that, is missing")
    caps = "-dac_override,-dac_read_search"
    return ["setpriv", f"--inh-caps={caps}", f"--bounding-set={caps}"]


UNREADABLE_INPUTS = [
    ("info", "{u}"),
    ("info", "{folder}"),
    ("extract", "{u}", "-o", "{out}"),
    ("extract", "{folder}", "-o", "{out}"),
    ("train", "{u}", "-o", "{out}"),
    ("evaluate", "{u}", "{model}"),
    ("evaluate", "{model}", "{u}"),
    ("convert", "{u}", "--model", "{model}", "-o", "{out}"),
    ("convert", "{log}", "--model", "{u}", "-o", "{out}"),
    ("plot", "{u}", "-o", "{out}.png"),
    ("plot", "{model}", "--samples", "{u}", "-o", "{out}.png"),
    ("plot", "--log", "{u}", "-o", "{out}.png"),
    ("plot", "--grids", "{u}", "-o", "{out}.png"),
    ("simulate", "-o", "{out}", "--config", "{u}"),
    ("simulate", "-o", "{out}", "--world", "{u}"),
]


@pytest.mark.parametrize("args", UNREADABLE_INPUTS, ids=" ".join)
def test_an_unreadable_input_is_one_line_naming_it(args: tuple[str, ...], tmp_path: Path) -> None:
    """Not typer's exit 2 and multi-line 'Invalid value for FILE: ... is not readable'."""
    prefix = _unable_to_read_everything()
    model, _ = known_grid_model(np.full((4, 4), 0.5))
    save_model(tmp_path / "m.npz", model, force=False)
    unreadable, folder = tmp_path / "u.npz", tmp_path / "bag"
    unreadable.write_bytes(b"never read")
    folder.mkdir()
    names = {
        "u": unreadable,
        "folder": folder,
        "model": tmp_path / "m.npz",
        "out": tmp_path / "o",
        "log": tmp_path / "l.mcap",  # not read: the model is read first
    }
    which = folder if "{folder}" in args else unreadable
    which.chmod(0)
    try:
        result = run_sonarcal(*(a.format(**names) for a in args), prefix=prefix)
    finally:
        which.chmod(0o700)
    # simulate says which file it is: "configuration …", "world file …"
    assert assert_clean_error(result).endswith(f" {which} cannot be read: Permission denied")


def test_demo_refuses_a_folder_it_cannot_use(tmp_path: Path) -> None:
    prefix = _unable_to_read_everything()
    outdir = tmp_path / "demo"
    outdir.mkdir(mode=0)
    try:
        result = run_sonarcal("demo", outdir, prefix=prefix)
    finally:
        outdir.chmod(0o700)
    assert assert_clean_error(result) == (
        f"error: folder {outdir} cannot be read and written: permission denied"
    )


@pytest.mark.parametrize("args", [("extract", "", "-o", "{out}"), ("info", "")], ids=" ".join)
def test_an_empty_argument_is_refused_not_read_as_this_folder(
    args: tuple[str, ...], tmp_path: Path
) -> None:
    """``sonarcal extract "$LOG"`` with LOG unset would read every .mcap here as one bag."""
    out = tmp_path / "x.npz"
    result = run_sonarcal(*(a.format(out=out) for a in args), cwd=tmp_path)
    error = assert_clean_error(result, code=2)
    assert error == "error: argument 2 is empty (an unset shell variable?): give a path or a value"
    assert not out.exists()


def test_simulate_warns_when_the_name_says_another_format(tmp_path: Path) -> None:
    result = run_sonarcal("simulate", "-o", tmp_path / "x.bag", "--episodes", 3)
    assert result.returncode == 0, result.stderr
    assert result.stderr.splitlines() == [
        f"warning: {tmp_path / 'x.bag'} gets an MCAP log (--format mcap) though its name ends in "
        ".bag: readers go by the content, but consider x.mcap"
    ]
    named = run_sonarcal("simulate", "-o", tmp_path / "x.mcap", "--episodes", 3)
    assert named.stderr == ""
