"""How fast ``fast`` and ``delta`` train the RBF network to the same validation loss.

On synthetic samples from a known P(occ | s) (:mod:`sonarcal.models.synthetic`, 16 × 16 grid,
readings at whole millimetres), each optimiser is fitted from scratch several times. From each fit's
curve of validation loss against wall time since ``fit()`` was called (statistics building
included), the time to come within 0.1 % of a target loss is read off; the figures are medians over
the repeats.

Two targets: the best validation loss any run reached (which only ``fast`` may reach) and the best
loss the delta rule reached (the same loss for both, giving the speed ratio).

Measured on one core: when the BLAS thread variables are not all 1, :func:`run` re-runs itself in
a child process with ``OPENBLAS_NUM_THREADS=OMP_NUM_THREADS=MKL_NUM_THREADS=1``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from sonarcal.models.network import RBFNetwork
from sonarcal.models.synthetic import synthetic_samples

TOLERANCE = 1e-3  # "within 0.1 %"
_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _time_to(curve: dict[str, list[float]], target: float) -> float | None:
    """Seconds until the validation loss first comes within TOLERANCE of target (None: never)."""
    for seconds, loss in zip(curve["seconds"], curve["validation_loss"], strict=True):
        if loss <= target * (1.0 + TOLERANCE):
            return seconds
    return None


def _median(values: list[float | None]) -> float | None:
    """Median, with a run that never reached the target counted as infinitely slow."""
    ranked = [np.inf if v is None else v for v in values]
    middle = statistics.median(ranked)
    return None if not np.isfinite(middle) else float(middle)


def _measure(quick: bool) -> dict[str, Any]:
    n = 20_000 if quick else 100_000
    repeats = {"fast": 3, "delta": 1} if quick else {"fast": 5, "delta": 3}
    epochs = {"fast": None, "delta": 6 if quick else 40}
    samples = synthetic_samples(n, rng=np.random.default_rng(0))
    curves: dict[str, list[dict[str, list[float]]]] = {"fast": [], "delta": []}
    totals: dict[str, list[float]] = {"fast": [], "delta": []}
    for optimizer in ("fast", "delta"):
        for _ in range(repeats[optimizer]):
            start = time.perf_counter()
            net = RBFNetwork(optimizer=optimizer, epochs=epochs[optimizer]).fit(samples)
            totals[optimizer].append(time.perf_counter() - start)
            curves[optimizer].append(net.history_)
    best = {k: min(min(c["validation_loss"]) for c in v) for k, v in curves.items()}
    overall = min(best.values())
    common = best["delta"]  # a loss both reach
    result: dict[str, Any] = {
        "n_samples": n,
        "grid": "16x16 at 0.25 m",
        "threads": {v: os.environ.get(v) for v in _THREAD_VARIABLES},
        "best_validation_loss": overall,
        "delta_best_validation_loss": common,
        "delta_gap_to_best": common / overall - 1.0,
    }
    for optimizer in ("fast", "delta"):
        result[optimizer] = {
            "repeats": repeats[optimizer],
            "seconds_total": statistics.median(totals[optimizer]),
            "steps": statistics.median(len(c["step"]) - 1 for c in curves[optimizer]),
            "best_validation_loss": best[optimizer],
            "seconds_to_best": _median([_time_to(c, overall) for c in curves[optimizer]]),
            "seconds_to_delta_best": _median([_time_to(c, common) for c in curves[optimizer]]),
        }
    fast_s, delta_s = (
        result["fast"]["seconds_to_delta_best"],
        result["delta"]["seconds_to_delta_best"],
    )
    result["ratio_to_same_loss"] = None if not (fast_s and delta_s) else delta_s / fast_s
    # the suite's common keys: the rate with its unit, the baseline and the ratio
    result["seconds"] = result["fast"]["seconds_to_best"]
    result["baseline"] = {
        "name": "the paper's delta rule to the same validation loss",
        "seconds": delta_s,
        "fast_seconds_to_the_same_loss": fast_s,
    }
    result["ratio"] = result["ratio_to_same_loss"]
    result["targets"] = {
        "fast_within_0.1%_of_best_in_1s": (result["fast"]["seconds_to_best"] or np.inf) <= 1.0,
        "fast_20x_faster_than_delta_to_same_loss": (result["ratio_to_same_loss"] or 0.0) >= 20.0,
    }
    return result


def _single_threaded() -> bool:
    return all(os.environ.get(v) == "1" for v in _THREAD_VARIABLES)


def run(quick: bool) -> dict[str, Any]:
    """Measure, print and return the figures (``quick``: 20k samples and fewer repeats)."""
    if _single_threaded():
        result = _measure(quick)
    else:
        env = {**os.environ, **dict.fromkeys(_THREAD_VARIABLES, "1")}
        root = str(Path(__file__).resolve().parents[1])
        code = f"import json, benchmarks.train as b; print(json.dumps(b._measure({quick!r})))"
        child = subprocess.run(
            [sys.executable, "-c", code],
            env=env,
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        )
        result = json.loads(child.stdout.strip().splitlines()[-1])
    _print(result)
    return result


def _fmt(seconds: float | None) -> str:
    return "never" if seconds is None else f"{seconds:.3f} s"


def _print(result: dict[str, Any]) -> None:
    print(f"train benchmark: {result['n_samples']:,} synthetic samples, {result['grid']}, one core")
    gap = 100 * result["delta_gap_to_best"]
    print(
        f"  best validation loss {result['best_validation_loss']:.6f}; the delta rule's best is "
        f"{result['delta_best_validation_loss']:.6f} ({gap:.2f} % above)"
    )
    for name in ("fast", "delta"):
        r = result[name]
        print(
            f"  {name:5s}: total {r['seconds_total']:.3f} s over {r['steps']} steps, "
            f"to within 0.1 % of the best {_fmt(r['seconds_to_best'])}, "
            f"of the delta rule's best {_fmt(r['seconds_to_delta_best'])} "
            f"(median of {r['repeats']})"
        )
    ratio = result["ratio_to_same_loss"]
    print(f"  ratio delta / fast to the same loss: {'n/a' if ratio is None else f'{ratio:.0f}x'}")
    print(f"  targets met: {result['targets']}")
