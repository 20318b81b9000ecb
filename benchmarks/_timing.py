"""Timing helpers shared by the benchmarks: a warm-up, then the median of repeats."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def median_seconds(function: Callable[[], T], repeats: int) -> tuple[float, T]:
    """Run ``function`` once to warm up, then ``repeats`` times: (median seconds, a result)."""
    result = function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result
