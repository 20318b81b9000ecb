"""The simulator's pure numpy core: worlds, the disc robot, the acoustic sonar, sense-and-drive.

``run_simulation(config, episodes=…, seed=…)`` yields :class:`Episode` values that the log writer
turns into ROS 2 messages; nothing here writes files or prints. See docs/simulator.md.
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
    load_config,
    with_overrides,
)
from .motion import DriveResult, dead_reckon, drive, odometry_increments
from .simulator import Episode, SimulationStats, run_simulation
from .sonar import first_echoes, read_range, read_ranges, speed_of_sound
from .world import World, load_world, random_world, rasterise, sample_free_pose, world_from_dict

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
    "run_simulation",
    "sample_free_pose",
    "speed_of_sound",
    "with_overrides",
    "world_from_dict",
]
