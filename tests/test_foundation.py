"""The package's shared pieces: CLI conventions, safe outputs, deterministic npz, the grid."""

from __future__ import annotations

import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sonarcal import Grid, InputError, OutputError, __version__
from sonarcal.core.npzfile import read_npz, write_npz
from sonarcal.core.outputs import atomic_output
from tests.conftest import REPO, assert_same_bytes, run_sonarcal


def test_version_is_printed() -> None:
    result = run_sonarcal("--version")
    assert result.returncode == 0
    assert result.stdout.strip() == f"sonarcal {__version__}"


def test_usage_error_exits_2() -> None:
    result = run_sonarcal("no-such-command")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr


def test_readme_test_command_is_what_ci_runs() -> None:
    readme = (REPO / "README.md").read_text()
    blocks = re.findall(r"```(?:bash|sh)?\n(.*?)```", readme, flags=re.S)
    commands = [line.strip() for block in blocks[:2] for line in block.splitlines() if line.strip()]
    assert len(commands) == 2, commands
    ci = [line.strip() for line in (REPO / ".ci" / "run").read_text().splitlines()]
    assert commands[1] in ci
    # from a fresh venv every time: any earlier one is removed before the command
    assert ci.index("rm -rf .venv .venv-lowest") < ci.index(commands[1])


def test_ci_names_the_python_it_found_when_none_is_new_enough(tmp_path: Path) -> None:
    fake = tmp_path / "python3"
    fake.write_text(
        '#!/bin/sh\nif [ "$1" = --version ]; then echo "Python 3.10.12"; exit 0; fi\nexit 1\n'
    )
    fake.chmod(0o755)
    dirname = shutil.which("dirname")
    assert dirname is not None
    (tmp_path / "dirname").symlink_to(dirname)  # the one other command the check needs
    result = subprocess.run(
        ["/bin/bash", str(REPO / ".ci" / "run")],
        env={"PATH": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 1
    assert result.stderr.strip() == (
        "error: sonarcal needs Python >= 3.11; python3 is Python 3.10.12"
    )


def test_atomic_output_refuses_existing_and_keeps_it(tmp_path: Path) -> None:
    target = tmp_path / "out.bin"
    target.write_bytes(b"precious")
    with pytest.raises(OutputError, match="--force"):
        atomic_output(target, force=False).__enter__()
    assert target.read_bytes() == b"precious"


def test_atomic_output_leaves_no_partial_file_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "out.bin"
    with pytest.raises(RuntimeError), atomic_output(target, force=False) as tmp:  # noqa: PT012
        tmp.write_bytes(b"half")
        raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_atomic_output_renames_when_done(tmp_path: Path) -> None:
    target = tmp_path / "out.bin"
    with atomic_output(target, force=False) as tmp:
        tmp.write_bytes(b"whole")
    assert target.read_bytes() == b"whole"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]


def test_atomic_output_unwritable_folder(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match="does not exist"):
        atomic_output(tmp_path / "missing" / "x.npz", force=False).__enter__()


def test_npz_is_deterministic_and_round_trips(tmp_path: Path) -> None:
    arrays = {"a": np.arange(5, dtype=np.float32), "b": np.ones((2, 3), dtype=np.int8)}
    meta = {"kind": "samples", "format_version": 1, "x": [1, 2]}
    write_npz(tmp_path / "one.npz", arrays, meta, force=False)
    write_npz(tmp_path / "two.npz", arrays, meta, force=False)
    assert_same_bytes(tmp_path / "one.npz", tmp_path / "two.npz")
    back, meta_back = read_npz(tmp_path / "one.npz", kind="samples", max_version=1)
    np.testing.assert_array_equal(back["a"], arrays["a"])
    np.testing.assert_array_equal(back["b"], arrays["b"])
    assert meta_back == meta


def test_npz_refuses_object_arrays(tmp_path: Path) -> None:
    crafted = tmp_path / "evil.npz"
    np.savez(
        crafted, meta=np.array('{"kind": "model"}'), payload=np.array([{"x": 1}], dtype=object)
    )
    with pytest.raises(InputError, match="object array"):
        read_npz(crafted, kind="model", max_version=1)


def test_npz_refuses_wrong_kind_and_newer_version(tmp_path: Path) -> None:
    write_npz(tmp_path / "m.npz", {}, {"kind": "model", "format_version": 9}, force=False)
    with pytest.raises(InputError, match="not a sonarcal samples file"):
        read_npz(tmp_path / "m.npz", kind="samples", max_version=1)
    with pytest.raises(InputError, match="newer"):
        read_npz(tmp_path / "m.npz", kind="model", max_version=1)


def test_npz_refuses_a_file_that_is_not_a_zip(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.npz"
    bogus.write_bytes(b"not a zip at all")
    with pytest.raises(InputError, match="not a readable"):
        read_npz(bogus, kind="model", max_version=1)
    assert zipfile.is_zipfile(bogus) is False


def test_grid_cells_follow_the_occupancy_grid_convention() -> None:
    grid = Grid(cells=16, resolution=0.25)
    assert grid.origin == -2.0
    points = np.array([[-2.0, -2.0], [0.1, -0.1], [1.99, 0.0], [2.0, 0.0]])
    row, col, inside = grid.cell_index(points)
    assert inside.tolist() == [True, True, True, False]
    assert (row[:3].tolist(), col[:3].tolist()) == ([0, 7, 8], [0, 8, 15])
    centres = grid.cell_centres()
    assert centres.shape == (16, 16, 2)
    np.testing.assert_allclose(centres[0, 0], [-1.875, -1.875])
    np.testing.assert_allclose(centres[3, 5], [-2 + 5.5 * 0.25, -2 + 3.5 * 0.25])


def test_debug_shows_the_traceback_a_bug_report_needs(tmp_path: Path) -> None:
    missing = tmp_path / "missing.npz"
    plain = run_sonarcal("train", missing, "-o", tmp_path / "m.npz")
    assert plain.returncode == 1
    assert "Traceback" not in plain.stderr
    debug = run_sonarcal("--debug", "train", missing, "-o", tmp_path / "m.npz")
    assert debug.returncode == 1
    assert "Traceback" in debug.stderr
    assert "InputError" in debug.stderr
