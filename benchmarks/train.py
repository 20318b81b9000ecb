"""How fast and how well ``fast`` trains the RBF network, against the strongest rivals a user has.

On synthetic samples from a known P(occ | s) (:mod:`sonarcal.models.synthetic`, 16 × 16 grid,
readings at whole millimetres), each optimiser is fitted from scratch on the same training and
validation samples:

- ``fast`` (the product's default), several repeats;
- the paper's delta rule (``--optimizer delta``, one sample at a time) for each γ of
  :data:`GAMMAS`, the γ with the lowest validation loss kept (``delta_tuned``; the product's
  default γ is ``delta_default``);
- a vectorised mini-batch delta rule (:func:`minibatch_delta`, what a user writing it with numpy
  would write: the same update summed over :data:`BATCH` samples) with γ tuned the same way;
- an independent check of the optimum: the output weights solved by exact ridge least squares
  from the samples themselves (not the statistics) at ``fast``'s widths and ridge; and the true
  model, the floor no fit can pass.

Quality is the Brier score on **test samples no optimiser saw** (drawn with another seed) and the
mean squared distance to the true probabilities there. Speed: from each fit's curve of validation
loss against wall time since ``fit()`` was called, the time to come within 0.1 % of a target loss
every optimiser reaches (the highest of their best validation losses), for each delta rule with the
γ of the grid that gets there soonest; medians over ``fast``'s repeats.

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
from numpy.typing import NDArray

from sonarcal.core.samples import UNKNOWN, Samples
from sonarcal.models.network import RBFNetwork, training_count
from sonarcal.models.rangestats import InputAxis
from sonarcal.models.rbf import BIAS, DEFAULT_LEARNING_RATE, MIN_WIDTH, design, max_width
from sonarcal.models.synthetic import ConeArcModel, synthetic_samples

TOLERANCE = 1e-3  # "within 0.1 %"
# the delta rules' γ grid, around the product's default 0.002 on both sides: a choice at the
# grid's edge would leave the rivals' tuning unfinished
GAMMAS = (0.00025, 0.0005, 0.001, DEFAULT_LEARNING_RATE, 0.004, 0.008, 0.016)
BATCH = 64
_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
FloatArray = NDArray[np.float64]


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


def _positions(axis: InputAxis, ranges: NDArray[np.floating]) -> FloatArray:
    """Readings (n,) as input positions in centre spacings."""
    return np.asarray((axis.positions(np.asarray(ranges)) - axis.low) / axis.spacing)


def minibatch_delta(
    net: RBFNetwork, samples: Samples, gamma: float, epochs: int
) -> tuple[RBFNetwork, dict[str, list[float]]]:
    """The delta rule on mini-batches of :data:`BATCH` samples, vectorised with numpy.

    Same parameters, start and split as ``net`` (its ``hidden`` and ``validation_fraction``),
    fixed centres; per batch ``ΔW = 2γ Σ (t − o) h`` over the labelled cells and the widths moved
    by the same error back-propagated; keeps the epoch with the lowest validation loss.

    Returns:
        (the fitted network, its curve: ``seconds`` and ``validation_loss`` per epoch).
    """
    start = time.perf_counter()
    axis = InputAxis(samples.sensor.min_range, samples.sensor.max_range, net.hidden)
    n_train = training_count(len(samples), net.validation_fraction)
    cells = samples.grid.cells**2
    labels = samples.labels.reshape(len(samples), cells)
    z = _positions(axis, samples.ranges)
    mask = labels != UNKNOWN
    target = np.where(mask, labels, 0).astype(np.float64)
    centres, widths = np.arange(net.hidden, dtype=np.float64), np.full(net.hidden, 0.5)
    weights = np.zeros((net.hidden, cells))
    val = slice(n_train, len(samples))

    def validation_loss() -> float:
        out = np.clip(BIAS + design(z[val], centres, widths) @ weights, 0.0, 1.0)
        return float(np.sum(mask[val] * (out - target[val]) ** 2) / max(mask[val].sum(), 1))

    curve = {"seconds": [time.perf_counter() - start], "validation_loss": [validation_loss()]}
    best = (curve["validation_loss"][0], widths.copy(), weights.copy())
    order_rng = np.random.default_rng(0)
    for _ in range(epochs):
        order = order_rng.permutation(n_train)
        for first in range(0, n_train, BATCH):
            pick = order[first : first + BATCH]
            scaled = (z[pick, None] - centres[None, :]) / widths[None, :]
            hidden = np.exp(-0.5 * scaled * scaled)
            error = mask[pick] * (target[pick] - BIAS - hidden @ weights)  # (B, C)
            back = (error @ weights.T) * hidden  # (B, H)
            weights += 2.0 * gamma * (hidden.T @ error)
            widths += 2.0 * gamma * np.sum(back * scaled * scaled, axis=0) / widths
            np.clip(widths, MIN_WIDTH, max_width(net.hidden), out=widths)
        curve["seconds"].append(time.perf_counter() - start)
        curve["validation_loss"].append(validation_loss())
        if curve["validation_loss"][-1] < best[0]:
            best = (curve["validation_loss"][-1], widths.copy(), weights.copy())
    fitted = RBFNetwork.from_parameters(
        axis,
        samples.grid,
        axis.low + centres * axis.spacing,
        best[1] * axis.spacing,
        best[2].reshape(net.hidden, samples.grid.cells, samples.grid.cells),
        hidden=net.hidden,
    )
    return fitted, curve


def least_squares_at(net: RBFNetwork, samples: Samples) -> RBFNetwork:
    """``net`` with its output weights re-solved by exact ridge least squares on the training
    samples (cell by cell, from the samples, not the statistics) at its own centres, widths and
    ridge."""
    n_train = training_count(len(samples), net.validation_fraction)
    cells = samples.grid.cells**2
    labels = samples.labels[:n_train].reshape(n_train, cells)
    centres, widths, _ = net._z_params()
    hidden = design(_positions(net.axis_, samples.ranges[:n_train]), centres, widths)
    weights = np.zeros((net.hidden, cells))
    for cell in range(cells):
        seen = labels[:, cell] != UNKNOWN
        if seen.any():
            h = hidden[seen]
            gram = h.T @ h + net.ridge_ * np.eye(net.hidden)
            weights[:, cell] = np.linalg.solve(gram, h.T @ (labels[seen, cell] - BIAS))
    return RBFNetwork.from_parameters(
        net.axis_,
        samples.grid,
        net.centres_,
        net.widths_,
        weights.reshape(net.hidden, samples.grid.cells, samples.grid.cells),
        hidden=net.hidden,
    )


def _test_scores(probability: FloatArray, test: Samples, truth: FloatArray) -> dict[str, float]:
    """Brier on the test labels and mean squared distance to the true probabilities there."""
    seen = test.labels != UNKNOWN
    return {
        "brier": float(np.mean((probability[seen] - test.labels[seen]) ** 2)),
        "mse_to_truth": float(np.mean((probability[seen] - truth[seen]) ** 2)),
    }


def _measure(quick: bool) -> dict[str, Any]:
    n = 20_000 if quick else 100_000
    fast_repeats = 3 if quick else 5
    epochs = 6 if quick else 40
    samples = synthetic_samples(n, rng=np.random.default_rng(0))
    test = synthetic_samples(n // 2, rng=np.random.default_rng(1))
    truth = ConeArcModel().probability(test.ranges, test.grid, test.sensor)
    fits: dict[str, tuple[RBFNetwork, list[dict[str, list[float]]], list[float]]] = {}

    def timed(name: str, fit: Any) -> None:
        start = time.perf_counter()
        net, curve = fit()
        seconds = time.perf_counter() - start
        _, curves, totals = fits.setdefault(name, (net, [], []))
        curves.append(curve)
        totals.append(seconds)

    for _ in range(fast_repeats):
        timed("fast", lambda: _with_history(RBFNetwork().fit(samples)))
    tuning: dict[str, dict[float, float]] = {"delta": {}, "minibatch": {}}
    for gamma in GAMMAS:
        delta = RBFNetwork(optimizer="delta", epochs=epochs, learning_rate=gamma)
        timed(f"delta@{gamma}", lambda d=delta: _with_history(d.fit(samples)))
        timed(
            f"minibatch@{gamma}", lambda g=gamma: minibatch_delta(RBFNetwork(), samples, g, epochs)
        )
        for kind, losses in tuning.items():
            losses[gamma] = min(fits[f"{kind}@{gamma}"][1][0]["validation_loss"])
    chosen = {kind: min(losses, key=losses.__getitem__) for kind, losses in tuning.items()}
    named = {
        "fast": fits["fast"],
        "delta_default": fits[f"delta@{DEFAULT_LEARNING_RATE}"],
        "delta_tuned": fits[f"delta@{chosen['delta']}"],
        "minibatch_tuned": fits[f"minibatch@{chosen['minibatch']}"],
    }
    # a loss every optimiser reaches: the highest of their best validation losses
    target = max(min(min(c["validation_loss"]) for c in fit[1]) for fit in named.values())
    optimum = least_squares_at(named["fast"][0], samples)
    scores = {
        name: _test_scores(fit[0].predict(test.ranges), test, truth) for name, fit in named.items()
    }
    scores["least_squares_at_fast_fit"] = _test_scores(optimum.predict(test.ranges), test, truth)
    scores["true_model"] = _test_scores(truth, test, truth)
    result: dict[str, Any] = {
        "n_samples": n,
        "n_test_samples": len(test),
        "grid": "16x16 at 0.25 m",
        "threads": {v: os.environ.get(v) for v in _THREAD_VARIABLES},
        "gammas": list(GAMMAS),
        "gamma_default": DEFAULT_LEARNING_RATE,
        "gamma_validation_loss": {k: {str(g): v for g, v in t.items()} for k, t in tuning.items()},
        "gamma_chosen": chosen,
        "target_validation_loss": target,
        "test": scores,
    }
    for name, (_, curves, totals) in named.items():
        result[name] = {
            "repeats": len(curves),
            "seconds_total": statistics.median(totals),
            "best_validation_loss": min(min(c["validation_loss"]) for c in curves),
            "seconds_to_target": _median([_time_to(c, target) for c in curves]),
        }
    for kind in tuning:  # speed: the γ that reaches the target soonest (tuned for speed)
        soonest = {g: _time_to(fits[f"{kind}@{g}"][1][0], target) for g in GAMMAS}
        reached = {g: t for g, t in soonest.items() if t is not None}
        fastest = min(reached, key=reached.__getitem__) if reached else None
        result[f"{kind}_tuned"]["seconds_to_target"] = None if fastest is None else reached[fastest]
        result[f"{kind}_tuned"]["gamma_soonest_to_target"] = fastest
    fast_s = result["fast"]["seconds_to_target"]
    ratios = {
        rival: (
            None
            if not (fast_s and result[rival]["seconds_to_target"])
            else result[rival]["seconds_to_target"] / fast_s
        )
        for rival in ("delta_default", "delta_tuned", "minibatch_tuned")
    }
    best_test = min(v["brier"] for k, v in scores.items() if k != "true_model")
    result["ratios_to_target"] = ratios
    result["fast_test_gap_to_best"] = scores["fast"]["brier"] / best_test - 1.0
    # the suite's common keys: the rate with its unit, the baseline and the ratio
    result["seconds"] = result["fast"]["seconds_total"]
    result["baseline"] = {
        "name": f"the paper's delta rule, the soonest γ of {list(GAMMAS)}, to the same loss",
        "seconds": result["delta_tuned"]["seconds_to_target"],
        "fast_seconds_to_the_same_loss": fast_s,
    }
    result["ratio"] = ratios["delta_tuned"]
    result["targets"] = {
        "fast_within_0.1%_of_best_test_loss_in_1s": result["fast_test_gap_to_best"] <= TOLERANCE
        and result["fast"]["seconds_total"] <= 1.0,
        "fast_20x_faster_than_tuned_delta_to_same_loss": (ratios["delta_tuned"] or 0.0) >= 20.0,
    }
    return result


def _with_history(net: RBFNetwork) -> tuple[RBFNetwork, dict[str, list[float]]]:
    return net, net.history_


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
    print(
        f"train benchmark: {result['n_samples']:,} synthetic samples "
        f"({result['n_test_samples']:,} more for the test), {result['grid']}, one core"
    )
    soonest = {k: result[f"{k}_tuned"]["gamma_soonest_to_target"] for k in result["gamma_chosen"]}
    print(f"  γ chosen on the validation loss: {result['gamma_chosen']}; soonest: {soonest}")
    for name in ("fast", "delta_default", "delta_tuned", "minibatch_tuned"):
        r, t = result[name], result["test"][name]
        print(
            f"  {name:15s}: total {r['seconds_total']:.3f} s, to the target validation loss "
            f"{_fmt(r['seconds_to_target'])}; test Brier {t['brier']:.6f}, "
            f"to truth {t['mse_to_truth']:.6f} (median of {r['repeats']})"
        )
    for name in ("least_squares_at_fast_fit", "true_model"):
        t = result["test"][name]
        print(f"  {name}: test Brier {t['brier']:.6f}, to truth {t['mse_to_truth']:.6f}")
    ratios = ", ".join(
        f"{k} {'n/a' if v is None else f'{v:.1f}x'}" for k, v in result["ratios_to_target"].items()
    )
    print(f"  time to the same loss, rival / fast: {ratios}")
    print(f"  targets met: {result['targets']}")
