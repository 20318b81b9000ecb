"""The simulator's one adapter: configuration and world files (TOML) read into its types.

Everything else in :mod:`sonarcal.sim` is pure: :func:`~sonarcal.sim.simulator.run_simulation`
and :func:`~sonarcal.sim.mapping.run_mapping_drive` take the world a configuration's
``world.file`` names as a :class:`~sonarcal.sim.world.World` (:func:`configured_world`), never
the file.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

from ..errors import ConfigError, InputError, unreadable
from .config import SimConfig, config_from_dict
from .world import World, world_from_dict


def _read_toml(path: Path, what: str) -> dict[str, Any]:
    """The parsed contents of the TOML file ``path`` (``what`` names it in errors)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise InputError(f"{what} {unreadable(path, err)}") from err
    except UnicodeDecodeError as err:
        raise InputError(f"{what} {path} is not UTF-8 text: {err}") from err
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path} is not valid TOML: {err}") from err


def load_config(path: Path | str, base: SimConfig | None = None) -> SimConfig:
    """Read a TOML configuration (sections ``[world] [robot] [sonar] [odometry] [drive]
    [mapping]``) over ``base`` (default: the defaults).

    A relative ``world.file`` is taken relative to the configuration file's folder.

    Raises:
        InputError: the file cannot be read.
        ConfigError: it is not TOML or holds an invalid key or value.
    """
    path = Path(path)
    data = _read_toml(path, "configuration")
    try:
        cfg = config_from_dict(data, base=base)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from err
    file = cfg.world.file
    if file and not Path(file).is_absolute():
        cfg = dataclasses.replace(
            cfg, world=dataclasses.replace(cfg.world, file=str(path.parent / file))
        )
    return cfg


def load_world(path: Path | str) -> World:
    """Read a TOML world file: a ``[room]`` outline and ``[[obstacle]]`` polygons or walls.

    Raises:
        InputError: the file cannot be read.
        ConfigError: it is not TOML, has an unknown key, or a bad vertex list or value.
    """
    path = Path(path)
    data = _read_toml(path, "world file")
    try:
        return world_from_dict(data)
    except InputError as err:
        raise type(err)(f"{path}: {err}") from err


def configured_world(config: SimConfig) -> World | None:
    """The fixed world ``config.world.file`` names, read; None when it names none (random
    worlds).

    Raises:
        InputError, ConfigError: as :func:`load_world`.
    """
    return load_world(config.world.file) if config.world.file else None
