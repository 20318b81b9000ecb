"""The convert stage: evidence, the local, odom and keyframe maps, the grids file, ground truth."""

from __future__ import annotations

from .convert import ConvertOptions, ConvertResult, convert_logs
from .evidence import BaseRate, Evidence
from .fusion import OdomMap
from .gridswriter import GridsWriter
from .mapfusion import AdaptSettings, MapFusion
from .truth import TruthMap, map_scores

__all__ = [
    "AdaptSettings",
    "BaseRate",
    "ConvertOptions",
    "ConvertResult",
    "Evidence",
    "GridsWriter",
    "MapFusion",
    "OdomMap",
    "TruthMap",
    "convert_logs",
    "map_scores",
]
