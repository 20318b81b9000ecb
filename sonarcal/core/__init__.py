"""Shared by every stage: the sensor grid, planar transforms, record types, progress, outputs."""

from __future__ import annotations

from .grid import Grid
from .npzfile import read_npz, write_npz
from .outputs import atomic_output, check_output
from .progress import ProgressFn, no_progress
from .records import Contacts, Odometry, Readings
from .samples import Samples, SensorLimits, file_sha256, load_samples, save_samples

__all__ = [
    "Contacts",
    "Grid",
    "Odometry",
    "ProgressFn",
    "Readings",
    "Samples",
    "SensorLimits",
    "atomic_output",
    "check_output",
    "file_sha256",
    "load_samples",
    "no_progress",
    "read_npz",
    "save_samples",
    "write_npz",
]
