"""The extract stage: sense-and-drive segmentation and labelling of logs into training samples."""

from __future__ import annotations

from .extract import (
    ExtractOptions,
    ExtractResult,
    ExtractSummary,
    extract_samples,
    samples_meta,
)
from .labelling import Footprint, label_path
from .segmentation import BuiltSamples, SampleBuilder

__all__ = [
    "BuiltSamples",
    "ExtractOptions",
    "ExtractResult",
    "ExtractSummary",
    "Footprint",
    "SampleBuilder",
    "extract_samples",
    "label_path",
    "samples_meta",
]
