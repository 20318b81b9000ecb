"""convert: readings/s of ``sonarcal convert`` with fusion and output, against conversion alone.

Input: a robot ranging at every odometry sample (10 Hz) on the test drive through the office
(:func:`sonarcal.logs.ranginglog.write_ranging_log`, ``sonarcal/data/test_drive.toml``). A model is
trained on synthetic samples with the simulated sonar's limits (its quality does not change the
work). Measured in the same run, each the median of several repeats after a warm-up:

- **fused**: :func:`sonarcal.maps.convert.convert_logs` with ``--map-cells 64`` and everything on
  (the default base-rate pass, per-reading sensor grids, local maps, the odom map once a second,
  ``/tf``, copied ground truth), from the log file to the grids file;
- **fused, one pass**: the same with ``reading_prior = "0.5"`` (no base-rate pass);
- **per-reading conversion**: ``model.predict`` of the same readings in one batch;
- **ring**: the fused rate on the same drive ranged by the Pioneer's front ring instead
  (:func:`~sonarcal.core.ring.pioneer3dx_front`: the same number of readings, transducer *j* mod 8
  at odometry sample *j*, eight ``/sonar/<i>`` topics, eight mounts), against the single sonar's.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._timing import median_seconds
from sonarcal.core.ring import pioneer3dx_front
from sonarcal.core.samples import SensorLimits
from sonarcal.logs.decode import RangeFilter, decode_ranges
from sonarcal.logs.ranginglog import write_ranging_log
from sonarcal.logs.rosio import open_log
from sonarcal.logs.topics import RING_RANGE_GLOB
from sonarcal.maps.convert import ConvertOptions, convert_logs
from sonarcal.models.synthetic import synthetic_samples
from sonarcal.models.training import train_model
from sonarcal.sim import load_config

TEST_DRIVE = Path(__file__).resolve().parents[1] / "sonarcal" / "data" / "test_drive.toml"
_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _ranges(path: Path) -> np.ndarray:
    with open_log(path) as log:
        store = log.typestore_for("/sonar/range")
        parts = []
        for window in log.iter_windows(["/sonar/range"]):
            batch = decode_ranges(window["/sonar/range"], store)
            valid, values = RangeFilter().apply(batch)
            parts.append(values[valid])
    return np.concatenate(parts)


def run(quick: bool = False) -> dict[str, Any]:
    """Measure; returns the ``convert`` entry of the benchmark JSON (unit: readings/s)."""
    episodes = 60 if quick else 300
    repeats = 3 if quick else 5
    config = load_config(TEST_DRIVE)
    sonar = config.sonar
    sensor = SensorLimits(sonar.min_range, sonar.max_range, sonar.field_of_view)
    samples = synthetic_samples(20_000, rng=np.random.default_rng(0), sensor=sensor)
    model = train_model(samples)
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "drive.mcap"
        readings = write_ranging_log(log, config, episodes=episodes, seed=1)
        size = log.stat().st_size
        out = Path(folder) / "grids.mcap"

        ring_log = Path(folder) / "ring.mcap"
        write_ranging_log(ring_log, config, episodes=episodes, seed=1, ring=pioneer3dx_front())

        def fused(prior: str, path: Path = log, topic: str = "/sonar/range") -> Any:
            options = ConvertOptions(
                range_topic=topic,
                map_cells=64,
                reading_prior=prior,  # type: ignore[arg-type]
            )
            return convert_logs([path], model, out, options, force=True)

        ring_s, ring = median_seconds(lambda: fused("readings", ring_log, RING_RANGE_GLOB), repeats)
        fused_s, result = median_seconds(lambda: fused("readings"), repeats)
        single_s, _ = median_seconds(lambda: fused("0.5"), repeats)
        ranges = _ranges(log)
        predict_s, _ = median_seconds(lambda: model.predict(ranges), max(repeats, 5))
        out_size = out.stat().st_size
    converted = result.summary["converted"]
    fused_rate = converted / fused_s
    per_reading = ranges.shape[0] / predict_s
    return {
        "readings_per_s": fused_rate,
        "fused_one_pass_readings_per_s": converted / single_s,
        "baseline": {
            "name": "per-reading conversion alone (model.predict of the same readings, one batch)",
            "readings_per_s": per_reading,
        },
        "ratio": fused_rate / per_reading,
        "ring": {
            "name": "the same drive ranged by pioneer3dx-front (8 topics, 8 mounts), fused",
            "readings_per_s": ring.summary["converted"] / ring_s,
            "converted": ring.summary["converted"],
            "transducers": len(ring.summary["sensors"]),
            "ratio_to_single": ring.summary["converted"] / ring_s / fused_rate,
        },
        "input": {
            "episodes": episodes,
            "readings": readings,
            "converted": converted,
            "log_bytes": size,
            "grids_bytes": out_size,
            "messages_written": result.summary["messages"],
            "map_cells": 64,
            "sensor_grid": f"{model.grid.cells}x{model.grid.cells} at {model.grid.resolution} m",
            "repeats": repeats,
        },
        "threads": {v: os.environ.get(v) for v in _THREAD_VARIABLES},
        "targets": {
            "fused_5k_readings_per_s": fused_rate >= 5_000,
            "per_reading_100k_readings_per_s": per_reading >= 100_000,
        },
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=False), indent=2))
