"""Helpers shared by the benchmarks: a warm-up then the median of repeats; peak memory."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path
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


def peak_rss_mb() -> float:
    """This process's peak resident size, MiB (VmHWM: ``ru_maxrss`` would carry the parent's
    high-water mark across exec)."""
    status = Path("/proc/self/status").read_text().splitlines()
    return int(next(line for line in status if line.startswith("VmHWM:")).split()[1]) / 1024
