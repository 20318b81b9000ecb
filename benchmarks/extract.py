"""extract: messages/s of ``sonarcal extract`` against plain mcap iteration of the same file.

The input is a simulated log (``sonarcal simulate`` defaults). The baseline is what any Python tool
pays just to walk the file: ``mcap.reader.make_reader(f).iter_messages(log_time_order=False)``
over every message, decoding nothing. sonarcal's figure includes reading, decoding the topics it
needs, segmentation and labelling (not writing the npz). Ratio = sonarcal's messages/s over the
baseline's, both counting every message in the file.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from benchmarks._timing import median_seconds
from sonarcal.labels.extract import ExtractOptions, extract_samples
from sonarcal.logs.simlog import write_simulation_log
from sonarcal.sim.config import default_config


def _iterate(path: Path) -> int:
    with path.open("rb") as stream:
        return sum(1 for _ in make_reader(stream).iter_messages(log_time_order=False))


_PEAK_RSS = """
import sys
from pathlib import Path
from benchmarks._timing import peak_rss_mb
from sonarcal.labels.extract import ExtractOptions, extract_samples
extract_samples([Path(sys.argv[1])], ExtractOptions())
print(peak_rss_mb())
"""


def _peak_rss_mb(path: Path) -> float:
    """Peak RSS extracting ``path`` in a fresh process, MiB."""
    child = subprocess.run(
        [sys.executable, "-c", _PEAK_RSS, str(path)], capture_output=True, text=True, check=True
    )
    return float(child.stdout.split()[-1])


def memory(folder: Path, episodes: int) -> dict[str, Any]:
    """Streaming check: peak RSS on a log 4× larger stays within 1.5× (target)."""
    small, large = folder / "small.mcap", folder / "large.mcap"
    write_simulation_log(small, default_config(), episodes=episodes, seed=1)
    write_simulation_log(large, default_config(), episodes=4 * episodes, seed=1)
    small_mb, large_mb = _peak_rss_mb(small), _peak_rss_mb(large)
    return {
        "episodes": [episodes, 4 * episodes],
        "bytes": [small.stat().st_size, large.stat().st_size],
        "peak_rss_mb": [small_mb, large_mb],
        "ratio": large_mb / small_mb,
    }


def run(quick: bool = False) -> dict[str, Any]:
    """Measure; returns the ``extract`` entry of the benchmark JSON."""
    episodes = 300 if quick else 1000
    repeats = 3 if quick else 5
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.mcap"
        _, messages = write_simulation_log(path, default_config(), episodes=episodes, seed=0)
        base_seconds, counted = median_seconds(lambda: _iterate(path), repeats)
        seconds, result = median_seconds(lambda: extract_samples([path], ExtractOptions()), repeats)
        size = path.stat().st_size
        rss = memory(Path(folder), 250 if quick else 1000)
    assert counted == messages
    return {
        "messages_per_s": messages / seconds,
        "samples_per_s": len(result.samples) / seconds,
        "baseline": {
            "name": "mcap iter_messages(log_time_order=False), same file",
            "messages_per_s": messages / base_seconds,
        },
        "ratio": base_seconds / seconds,
        "input": {"episodes": episodes, "messages": messages, "bytes": size, "repeats": repeats},
        "memory": rss,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=False), indent=2))
