"""The simulator configuration: defaults, TOML round trip, overrides and validation errors."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import pytest

from sonarcal.errors import ConfigError, InputError
from sonarcal.sim import (
    SimConfig,
    config_from_dict,
    config_to_dict,
    default_config,
    load_config,
    with_overrides,
)
from sonarcal.sim.config import describe_fields


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _to_toml(data: dict[str, dict[str, Any]]) -> str:
    lines = []
    for section, values in data.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def test_defaults_match_the_specification() -> None:
    cfg = default_config()
    assert cfg.world.world_every == 100
    assert cfg.robot.radius == 0.25
    assert cfg.sonar.min_range == 0.15
    assert cfg.sonar.max_range == 5.0
    assert cfg.sonar.beam_width == pytest.approx(math.radians(30))
    assert cfg.sonar.calibration_temperature_c == 20.0
    assert cfg.sonar.mount == (0.0, 0.0, 0.0)
    assert cfg.drive.segments == 5
    assert cfg.drive.odom_rate_hz == 10.0
    assert cfg.drive.after_collision == "relocate"


def test_toml_round_trip_of_every_key(tmp_path: Path) -> None:
    changed = with_overrides(
        default_config(),
        **{
            "world.world_every": 7,
            "robot.speed": 0.3,
            "sonar.mount": [0.2, -0.05, 0.5],
            "sonar.corner_reflections": False,
            "odometry.curvature_error": -0.01,
            "drive.after_collision": "reverse",
        },
    )
    data = config_to_dict(changed)
    json.dumps(data)  # JSON-able as it stands
    path = tmp_path / "sim.toml"
    path.write_text(_to_toml(data))
    loaded = load_config(path)
    assert loaded == changed
    assert config_to_dict(loaded) == data
    assert loaded.sonar.mount == (0.2, -0.05, 0.5)
    assert config_from_dict(data) == changed


def test_partial_file_overrides_only_its_keys(tmp_path: Path) -> None:
    path = tmp_path / "sim.toml"
    path.write_text("[sonar]\nmax_range = 3\nair_temperature_c = 5\n[drive]\nsegments = 2\n")
    cfg = load_config(path)
    assert cfg.sonar.max_range == 3.0
    assert isinstance(cfg.sonar.max_range, float)
    assert cfg.sonar.air_temperature_c == 5.0
    assert cfg.drive.segments == 2
    assert (
        dataclasses.replace(cfg.sonar, max_range=5.0, air_temperature_c=20.0) == SimConfig().sonar
    )
    assert cfg.world == SimConfig().world


@pytest.mark.parametrize(
    ("toml", "pattern"),
    [
        ("[sonar]\nmax_rang = 3", r"unknown key sonar\.max_rang; valid keys: .*max_range"),
        (
            "[sonr]\nmax_range = 3",
            r"unknown section \[sonr\]; valid sections: drive, mapping, odometry",
        ),
        ('[sonar]\nmax_range = "far"', r"sonar\.max_range must be a number"),
        ("[sonar]\nmax_range = -1.0", r"sonar\.max_range must be >= 0\.01"),
        ("[sonar]\nmin_range = 6.0", r"sonar\.min_range \(6\.0\) must be below sonar\.max_range"),
        ("[drive]\nsegments = 2.5", r"drive\.segments must be an integer"),
        ("[drive]\nsegments = true", r"drive\.segments must be an integer"),
        ("[drive]\nsegments = 0", r"drive\.segments must be in \[1, 1000\]"),
        ("[robot]\nspeed = 1e9", r"robot\.speed must be in \(0, 10\]"),  # never moved: 1 µs drives
        ("[robot]\nturn_rate = 1e6", r"robot\.turn_rate must be in \(0, 20\]"),
        (
            '[drive]\nafter_collision = "bounce"',
            r"drive\.after_collision must be one of 'relocate'",
        ),
        ("[sonar]\ncorner_reflections = 1", r"sonar\.corner_reflections must be true or false"),
        ("[sonar]\nmount = [1, 2]", r"sonar\.mount must be a list of 3 numbers"),
        ('[sonar]\nmount = [1, 2, "x"]', r"sonar\.mount\[2\] must be a number"),
        (
            "[world]\nroom_size_min = 9.0\nroom_size_max = 5.0",
            r"world\.room_size_min .* must not exceed",
        ),
        ("[odometry]\nrotation_scale_error = 0.9", r"odometry\.rotation_scale_error must be in"),
        ("sonar = 3", r"\[sonar\] must be a table"),
    ],
)
def test_invalid_files_name_the_key(tmp_path: Path, toml: str, pattern: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    with pytest.raises(ConfigError, match=pattern) as info:
        load_config(path)
    assert str(info.value).startswith(f"{path}: ")


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"configuration .* cannot be read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[sonar\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_overrides_for_the_cli_flags() -> None:
    cfg = with_overrides(default_config(), drive__segments=3, drive__odom_rate_hz=25)
    cfg = with_overrides(cfg, **{"world.world_every": 10})
    assert (cfg.drive.segments, cfg.drive.odom_rate_hz, cfg.world.world_every) == (3, 25.0, 10)
    with pytest.raises(ConfigError, match=r"drive\.odom_rate_hz must be in"):
        with_overrides(cfg, drive__odom_rate_hz=0)
    with pytest.raises(ConfigError, match=r"unknown key drive\.speed"):
        with_overrides(cfg, drive__speed=1.0)
    with pytest.raises(ConfigError, match=r"must be 'section\.key'"):
        with_overrides(cfg, segments=3)


def test_direct_construction_is_validated_too() -> None:
    with pytest.raises(ConfigError, match=re.escape("robot.radius must be >= 0.01")):
        dataclasses.replace(default_config().robot, radius=0.0)


def test_world_file_is_relative_to_the_config(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "sim.toml"
    path.write_text('[world]\nfile = "office.toml"\n')
    assert load_config(path).world.file == str(tmp_path / "sub" / "office.toml")


def test_every_key_is_documented() -> None:
    rows = describe_fields()
    assert len(rows) == sum(len(v) for v in config_to_dict(default_config()).values())
    assert all(doc for _, doc, _ in rows)


def test_docs_list_every_key_with_its_default() -> None:
    text = (Path(__file__).parents[1] / "docs" / "simulator.md").read_text(encoding="utf-8")
    for key, _, default in describe_fields():
        row = next((line for line in text.splitlines() if line.startswith(f"| `{key}` |")), None)
        assert row is not None, f"docs/simulator.md lacks a row for {key}"
        cell = row.split("|")[2].strip().replace("−", "-")
        if isinstance(default, bool):
            assert cell == str(default).lower()
        elif isinstance(default, int | float):
            assert float(cell.split()[0]) == pytest.approx(default, abs=1e-4), key
