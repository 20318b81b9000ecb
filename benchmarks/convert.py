"""convert: readings/s of ``sonarcal convert`` with fusion and output, against conversion alone.

Input: a robot ranging at every odometry sample (10 Hz) on the test drive through the office
(:func:`sonarcal.logs.ranginglog.write_ranging_log`, ``sonarcal/data/test_drive.toml``). A model is
trained on synthetic samples with the simulated sonar's limits (its quality does not change the
work). Measured in the same run, each the median of several repeats after a warm-up:

- **fused**: :func:`sonarcal.maps.convert.convert_logs` with ``--map-cells 64`` and everything on
  (the default base-rate pass, per-reading sensor grids, local maps, the odom map once a second,
  ``/tf``, copied ground truth), from the log file to the grids file;
- **fused, one pass**: the same with ``reading_prior = "0.5"`` (no base-rate pass);
- **a plain loop** (the baseline, issue 14: what a user would write): for each reading in turn,
  ``model.predict`` of that reading, its log-odds, and ``np.add.at`` of them into one odom map at
  the footprint's cells (each sensor-grid cell's centre placed by the reading's sensor pose) — no
  base rate, no local map, no output, the poses given (decoded and interpolated outside the
  timing), so the baseline does less than convert;
- **per-reading conversion**: ``model.predict`` of the same readings in one batch (for scale);
- **ring**: the fused rate on the same drive ranged by the Pioneer's front ring instead
  (:func:`~sonarcal.core.ring.pioneer3dx_front`: the same number of readings, transducer *j* mod 8
  at odometry sample *j*, eight ``/sonar/<i>`` topics, eight mounts), against the single sonar's.

Ratio = convert's fused readings/s over the plain loop's.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._timing import median_seconds
from sonarcal.core import se2
from sonarcal.core.ring import pioneer3dx_front
from sonarcal.core.samples import SensorLimits
from sonarcal.logs.decode import RangeFilter, decode_odometry, decode_ranges
from sonarcal.logs.ranginglog import write_ranging_log
from sonarcal.logs.rosio import open_log
from sonarcal.logs.topics import ODOM_TOPIC, RANGE_TOPIC, RING_RANGE_GLOB
from sonarcal.maps.convert import ConvertOptions, convert_logs
from sonarcal.models.synthetic import synthetic_samples
from sonarcal.models.training import train_model
from sonarcal.sim import load_config

TEST_DRIVE = Path(__file__).resolve().parents[1] / "sonarcal" / "data" / "test_drive.toml"
_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _sensor_poses(path: Path, mount: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Valid readings (n,) m and their sensor poses (n, 3) in odom: the odometry sample at each
    reading's log time (the ranging log reads at every odometry sample), composed with ``mount``."""
    with open_log(path) as log:
        store = log.typestore_for(ODOM_TOPIC)
        batches = [decode_odometry(w[ODOM_TOPIC], store) for w in log.iter_windows([ODOM_TOPIC])]
    odom_t = np.concatenate([b.time_ns for b in batches])
    odom = np.concatenate([b.pose for b in batches])
    reading_t, ranges = _reading_times(path)
    index = np.clip(np.searchsorted(odom_t, reading_t), 0, odom_t.shape[0] - 1)
    return ranges, se2.compose(odom[index], mount)


def _reading_times(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open_log(path) as log:
        store = log.typestore_for(RANGE_TOPIC)
        times, parts = [], []
        for window in log.iter_windows([RANGE_TOPIC]):
            batch = window[RANGE_TOPIC]
            valid, values = RangeFilter().apply(decode_ranges(batch, store))
            times.append(batch.log_time[valid])
            parts.append(values[valid])
    return np.concatenate(times), np.concatenate(parts)


def plain_loop(model: Any, ranges: np.ndarray, sensor_poses: np.ndarray) -> np.ndarray:
    """The baseline: one reading at a time into an odom map of 0.25 m cells (4096² bounded)."""
    res = model.grid.resolution
    centres = model.grid.cell_centres().reshape(-1, 2)
    odom = np.zeros((4096, 4096))
    for s, pose in zip(ranges, sensor_poses, strict=True):
        p = np.clip(model.predict(np.array([s]))[0].reshape(-1), 0.05, 0.95)
        cells = np.floor(se2.transform_points(pose, centres) / res).astype(np.int64) + 2048
        np.add.at(odom, (cells[:, 1], cells[:, 0]), np.log(p / (1 - p)))
    return odom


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

        def fused(prior: str, path: Path = log, topic: str = RANGE_TOPIC) -> Any:
            options = ConvertOptions(
                range_topic=topic,
                map_cells=64,
                reading_prior=prior,  # type: ignore[arg-type]
            )
            return convert_logs([path], model, out, options, force=True)

        ring_s, ring = median_seconds(lambda: fused("readings", ring_log, RING_RANGE_GLOB), repeats)
        fused_s, result = median_seconds(lambda: fused("readings"), repeats)
        single_s, _ = median_seconds(lambda: fused("0.5"), repeats)
        _, ranges = _reading_times(log)
        predict_s, _ = median_seconds(lambda: model.predict(ranges), max(repeats, 5))
        loop_ranges, poses = _sensor_poses(log, np.asarray(sonar.mount, dtype=np.float64))
        loop_s, _ = median_seconds(lambda: plain_loop(model, loop_ranges, poses), repeats)
        out_size = out.stat().st_size
    converted = result.summary.converted
    fused_rate = converted / fused_s
    per_reading = ranges.shape[0] / predict_s
    loop_rate = loop_ranges.shape[0] / loop_s
    return {
        "readings_per_s": fused_rate,
        "fused_one_pass_readings_per_s": converted / single_s,
        "baseline": {
            "name": "a plain per-reading numpy loop into one odom map (no outputs)",
            "readings_per_s": loop_rate,
        },
        "ratio": fused_rate / loop_rate,
        "conversion_alone": {
            "name": "model.predict of the same readings, one batch",
            "readings_per_s": per_reading,
        },
        "ring": {
            "name": "the same drive ranged by pioneer3dx-front (8 topics, 8 mounts), fused",
            "readings_per_s": ring.summary.converted / ring_s,
            "converted": ring.summary.converted,
            "transducers": len(ring.summary.sensors),
            "ratio_to_single": ring.summary.converted / ring_s / fused_rate,
        },
        "input": {
            "episodes": episodes,
            "readings": readings,
            "converted": converted,
            "log_bytes": size,
            "grids_bytes": out_size,
            "messages_written": result.summary.messages,
            "map_cells": 64,
            "sensor_grid": f"{model.grid.cells}x{model.grid.cells} at {model.grid.resolution} m",
            "repeats": repeats,
        },
        "threads": {v: os.environ.get(v) for v in _THREAD_VARIABLES},
        "targets": {
            "fused_5k_readings_per_s": fused_rate >= 5_000,
            "per_reading_100k_readings_per_s": per_reading >= 100_000,
            "twice_the_plain_loop": fused_rate >= 2.0 * loop_rate,
        },
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=False), indent=2))
