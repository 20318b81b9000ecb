"""The simulator's pure numpy core: worlds, the disc robot, the acoustic sonar, sense-and-drive.

``run_simulation(config, episodes=…, seed=…)`` yields :class:`Episode` values that the log writer
turns into ROS 2 messages; nothing here prints, and only :mod:`.files` reads files (the TOML
configuration and world files). See docs/simulator.md.
"""

from .config import (
    DriveConfig,
    OdometryConfig,
    RobotConfig,
    SimConfig,
    SonarConfig,
    WorldConfig,
    config_from_dict,
    config_to_dict,
    default_config,
    with_overrides,
)
from .files import configured_world, load_config, load_world
from .motion import DriveResult, dead_reckon, drive, odometry_increments
from .simulator import Episode, SimulationStats, run_simulation
from .sonar import first_echoes, read_range, read_ranges, speed_of_sound
from .world import World, random_world, rasterise, require_world, sample_free_pose, world_from_dict

__all__ = [
    "DriveConfig",
    "DriveResult",
    "Episode",
    "OdometryConfig",
    "RobotConfig",
    "SimConfig",
    "SimulationStats",
    "SonarConfig",
    "World",
    "WorldConfig",
    "config_from_dict",
    "config_to_dict",
    "configured_world",
    "dead_reckon",
    "default_config",
    "drive",
    "first_echoes",
    "load_config",
    "load_world",
    "odometry_increments",
    "random_world",
    "rasterise",
    "read_range",
    "read_ranges",
    "require_world",
    "run_simulation",
    "sample_free_pose",
    "speed_of_sound",
    "with_overrides",
    "world_from_dict",
]
