"""Reading robot logs (MCAP, rosbag2, ROS 1 bags) window by window, and writing simulated ones."""

from __future__ import annotations

from .contacts import ContactInterpreter, check_contact_type
from .decode import RangeFilter, decode_odometry, decode_planar_poses, decode_ranges
from .poses import PoseTrack
from .rosio import LogFile, RawBatch, decode_fields, open_log, require_topics
from .simlog import SimulationSummary, write_simulation_log
from .stream import LogStream, Window, read_logs
from .tf import StaticTree
from .totals import StreamTotals

__all__ = [
    "ContactInterpreter",
    "LogFile",
    "LogStream",
    "PoseTrack",
    "RangeFilter",
    "RawBatch",
    "SimulationSummary",
    "StaticTree",
    "StreamTotals",
    "Window",
    "check_contact_type",
    "decode_fields",
    "decode_odometry",
    "decode_planar_poses",
    "decode_ranges",
    "open_log",
    "read_logs",
    "require_topics",
    "write_simulation_log",
]
