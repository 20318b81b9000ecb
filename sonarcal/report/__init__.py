"""What info and plot show: file summaries, what is read back from logs and grids, the figures."""

from __future__ import annotations

from .drawing import PlotRequest, draw
from .info import describe
from .views import read_grids, read_world

__all__ = [
    "PlotRequest",
    "describe",
    "draw",
    "read_grids",
    "read_world",
]
