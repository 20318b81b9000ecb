"""Fleet stage (issue 16): extract over 8 logs serially, on 2 worker processes, on a 2-worker Dask
``LocalCluster``; peak memory of ``extract --stats`` over 8 logs against one log."""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

LOGS = 8


def _sonarcal(*args: str | Path) -> float:
    """Seconds of one ``python -m sonarcal`` run (it must succeed)."""
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "sonarcal", *map(str, args)], check=True, capture_output=True
    )
    return time.perf_counter() - start


def _children_peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024


def run(quick: bool) -> dict[str, Any]:
    """``speedup_jobs2``, ``speedup_dask2`` (seconds of ``--jobs 1`` over theirs) and memory."""
    from distributed import LocalCluster  # noqa: PLC0415  (the optional extra)

    episodes = "150" if quick else "1000"
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        logs = [work / f"robot{i}.mcap" for i in range(LOGS)]
        for i, log in enumerate(logs):
            _sonarcal("simulate", "-o", log, "--episodes", episodes, "--seed", str(i))
        out = work / "out.npz"
        one_log = _sonarcal("extract", logs[0], "-o", out, "--stats", "--jobs", "1", "--force")
        one_peak = _children_peak_mb()
        serial = _sonarcal("extract", *logs, "-o", out, "--stats", "--jobs", "1", "--force")
        eight_peak = _children_peak_mb()
        jobs2 = _sonarcal("extract", *logs, "-o", out, "--jobs", "2", "--force")
        serial_samples = _sonarcal("extract", *logs, "-o", out, "--jobs", "1", "--force")
        with LocalCluster(
            n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
        ) as cluster:
            address = cluster.scheduler_address
            dask2 = _sonarcal("extract", *logs, "-o", out, "--scheduler", address, "--force")
    return {
        "logs": LOGS,
        "episodes_per_log": int(episodes),
        "seconds": jobs2,
        "timings_s": {
            "jobs1": serial_samples,
            "jobs2": jobs2,
            "dask2": dask2,
            "stats_one_log": one_log,
            "stats_jobs1": serial,
        },
        "speedup_jobs2": serial_samples / jobs2,
        "speedup_dask2": serial_samples / dask2,
        "memory": {
            "stats_peak_rss_mb_one_log": one_peak,
            "stats_peak_rss_mb_all_logs": eight_peak,
            "ratio": eight_peak / one_peak,
        },
    }
