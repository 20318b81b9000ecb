"""The convert stage: evidence, classical models, the local, odom and keyframe maps, the grids
file, ground truth and the map score."""

from __future__ import annotations

from .convert import ConvertOptions, ConvertResult, convert_logs
from .evidence import BaseRate, Evidence
from .fusion import OdomMap
from .gridswriter import GridsWriter
from .mapfusion import AdaptSettings, MapFusion
from .mapscore import score_map
from .truth import TruthMap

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
    "score_map",
]
