"""Training and evaluation as ``sonarcal train`` and ``sonarcal evaluate`` run them.

:func:`train_model` splits the samples by time into training, validation and test parts (the last
``test_fraction`` is the test part, the last ``validation_fraction`` of the rest the validation
part), fits the network and every baseline on the same training part (the network tunes its ridge
and stops early on the validation part) and scores them on all three: only the test part is
held out from everything. :func:`evaluate_model` scores a trained model on any samples set,
overall, per range bin and in the beam (:mod:`sonarcal.models.fieldofview`). Range bins:
``RANGE_BINS`` equal-width bins over the model's ``[min_range, max_range]``, then ``-inf`` (too
close) and ``+inf`` (no echo).
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid
from ..core.progress import ProgressFn, no_progress
from ..core.samples import UNKNOWN, Samples, SensorLimits
from ..core.trainstats import LabelTable, TrainingStats, split_blocks
from ..errors import InputError
from .baselines import BaseRateModel, GaussianModel, HistogramModel, PriorModel
from .conefit import fit_cone
from .fieldofview import in_beam_cells
from .metrics import ScoreAccumulator
from .modelfile import Predictor, TrainedModel
from .network import Optimizer, RBFNetwork, time_split
from .rangestats import InputAxis, RangeStats, stats_from_labels, stats_from_table
from .rbf import DEFAULT_LEARNING_RATE
from .support import FusionPolicy

RANGE_BINS = 5
_CHUNK = 4096


def range_bins(sensor: SensorLimits) -> list[dict[str, Any]]:
    """The per-range-bin report's bins: name and limits in metres."""
    edges = np.linspace(sensor.min_range, sensor.max_range, RANGE_BINS + 1)
    bins: list[dict[str, Any]] = [
        {"range": f"{lo:.2f}–{hi:.2f} m", "low": float(lo), "high": float(hi)}
        for lo, hi in itertools.pairwise(edges)
    ]
    bins.append({"range": "too close", "low": float("-inf"), "high": float("-inf")})
    bins.append({"range": "no echo", "low": float("inf"), "high": float("inf")})
    return bins


def range_bin_index(ranges: NDArray[np.floating], sensor: SensorLimits) -> NDArray[np.int64]:
    """(n,) bin of each reading in :func:`range_bins` order (finite readings clipped to limits)."""
    s = np.asarray(ranges, dtype=np.float64)
    span = sensor.max_range - sensor.min_range
    finite = np.floor((np.where(np.isfinite(s), s, 0.0) - sensor.min_range) / span * RANGE_BINS)
    finite = np.clip(finite, 0, RANGE_BINS - 1).astype(np.int64)
    return np.where(np.isfinite(s), finite, np.where(s > 0, RANGE_BINS + 1, RANGE_BINS))


def _check_labels(samples: Samples, what: str) -> None:
    if samples.n_labels == 0:
        raise InputError(
            f"{what} hold no labelled cells (every label is -1 unknown); "
            "nothing to train or score — check the contact topic when extracting"
        )


def train_model(
    samples: Samples,
    *,
    hidden: int = 20,
    optimizer: Optimizer = "fast",
    seed: int = 0,
    learn_centres: bool = False,
    epochs: int | None = None,
    learning_rate: float | None = None,
    validation_fraction: float = 0.2,
    test_fraction: float = 0.2,
    samples_sha256: str | None = None,
    progress: ProgressFn = no_progress,
) -> TrainedModel:
    """Fit the network and the baselines on the training part and score them on every part.

    Args:
        samples: labelled readings (any order; split by stamps).
        hidden, optimizer, seed, learn_centres, epochs, learning_rate, validation_fraction:
            the network's hyper-parameters (see :class:`~sonarcal.models.network.RBFNetwork`);
            ``validation_fraction`` is of the samples before the test part.
        test_fraction: the last fraction of the samples by time, held out from every fit and
            choice; 0 scores on no test part.
        samples_sha256: the samples file's digest, recorded in the model's meta.
        progress: called as training proceeds, with the current validation loss.

    Raises:
        InputError: no labelled cells, or invalid hyper-parameters.
    """
    _check_labels(samples, "the samples")
    if not 0.0 <= test_fraction < 1.0:
        raise InputError(f"--test-fraction must be in [0, 1), got {test_fraction!r}")
    fitted, test = time_split(samples, test_fraction)
    _check_labels(fitted, "the samples before the test part")
    network = _network(
        hidden,
        optimizer=optimizer,
        seed=seed,
        learn_centres=learn_centres,
        epochs=epochs,
        learning_rate=learning_rate,
        validation_fraction=validation_fraction,
    ).fit(fitted, progress=progress)
    train, val = time_split(fitted, validation_fraction)
    stats = stats_from_labels(network.axis_, train.ranges, train.labels)
    parts = {"training": train, "validation": val, "test": test}
    fit = _Fit(
        network,
        stats,
        LabelTable.from_samples(train),
        samples.grid,
        samples.sensor,
        fusion=FusionPolicy.learned(
            LabelTable.from_samples(fitted), transducers=len(samples.transducers)
        ),
    )
    meta: dict[str, Any] = {"seed": seed, "samples_sha256": samples_sha256}
    meta["n_samples"] = len(samples)
    meta["transducers"] = [t.to_json() for t in samples.transducers]
    meta |= {"n_labels": samples.n_labels, "test_fraction": test_fraction, "n_test": len(test)}
    scores = {
        k: evaluate_model(fit.model(), v)["models"] if v.n_labels else None
        for k, v in parts.items()
    }
    return fit.finish(meta, scores)


def train_model_stats(
    stats: TrainingStats,
    *,
    hidden: int = 20,
    seed: int = 0,
    learn_centres: bool = False,
    epochs: int | None = None,
    validation_fraction: float = 0.2,
    test_fraction: float = 0.2,
    inputs: list[dict[str, str]] | None = None,
    progress: ProgressFn = no_progress,
) -> TrainedModel:
    """:func:`train_model` (``fast`` optimiser) on statistics: the parts are whole blocks
    (:func:`~sonarcal.core.trainstats.split_blocks`); ``inputs`` (path, sha256, kind) go to meta.

    Raises:
        InputError: no labelled cells before the test part, or invalid hyper-parameters.
    """
    if not 0.0 <= test_fraction < 1.0:
        raise InputError(f"--test-fraction must be in [0, 1), got {test_fraction!r}")
    blocks = split_blocks(stats, test_fraction, validation_fraction)
    tables = stats.tables(blocks)
    if tables["training"].n_labels == 0:
        raise InputError(
            "the training part of the statistics holds no labelled cells; nothing to learn"
        )
    axis = InputAxis(stats.sensor.min_range, stats.sensor.max_range, hidden)
    train = stats_from_table(axis, tables["training"])
    val_table = tables["validation"]
    val = stats_from_table(axis, val_table) if val_table.n_samples else None
    network = _network(
        hidden,
        optimizer="fast",
        seed=seed,
        learn_centres=learn_centres,
        epochs=epochs,
        learning_rate=None,
        validation_fraction=validation_fraction,
    )
    counts = {"n_train": tables["training"].n_samples, "n_validation": val_table.n_samples}
    network.fit_stats(train, val, **counts, grid=stats.grid, progress=progress)
    fit = _Fit(
        network,
        train,
        tables["training"],
        stats.grid,
        stats.sensor,
        fusion=FusionPolicy.learned(
            LabelTable.pooled([tables["training"], val_table]), transducers=len(stats.transducers)
        ),
    )
    n_labels = sum(t.n_labels for t in tables.values())
    meta: dict[str, Any] = {"seed": seed, "inputs": inputs, "n_samples": stats.n_samples}
    meta["transducers"] = [t.to_json() for t in stats.transducers]
    meta |= {"n_labels": n_labels, "test_fraction": test_fraction}
    meta |= {"n_test": tables["test"].n_samples, "from_statistics": True}
    model = fit.model()
    scores = {
        k: evaluate_table(model, t)["models"] if t.n_labels else None for k, t in tables.items()
    }
    return fit.finish(meta, scores)


def _network(
    hidden: int,
    *,
    optimizer: Optimizer,
    seed: int,
    learn_centres: bool,
    epochs: int | None,
    learning_rate: float | None,
    validation_fraction: float,
) -> RBFNetwork:
    return RBFNetwork(
        hidden,
        optimizer=optimizer,
        learn_centres=learn_centres,
        learning_rate=DEFAULT_LEARNING_RATE if learning_rate is None else learning_rate,
        epochs=epochs,
        validation_fraction=validation_fraction,
        seed=seed,
    )


class _Fit:
    """The fitted network and what is fitted beside it on the same training part; the fusion
    policy's mask from every label before the test part (the network's training and validation
    parts: the mask picks cells, and more counts pick them more surely)."""

    def __init__(
        self,
        network: RBFNetwork,
        stats: RangeStats,
        table: LabelTable,
        grid: Grid,
        sensor: SensorLimits,
        *,
        fusion: FusionPolicy,
    ) -> None:
        """``table``: the training part's labels; ``fusion``: the policy learned from the
        labels before the test part."""
        self.network, self.grid, self.sensor = network, grid, sensor
        self.gaussian = GaussianModel().fit_stats(stats, grid, sensor)
        self.histogram = HistogramModel().fit_stats(stats, grid, sensor)
        self.baselines: dict[str, Predictor] = {
            "gaussian": self.gaussian,
            "histogram": self.histogram,
            "base_rate": BaseRateModel().fit_stats(stats, grid, sensor),
            "prior": PriorModel().fit_stats(stats, grid, sensor),
        }
        self.fusion = fusion
        self.cone = fit_cone(table)

    def model(self) -> TrainedModel:
        return TrainedModel(self.grid, self.sensor, self.network, self.baselines)

    def finish(self, meta: dict[str, Any], scores: dict[str, Any]) -> TrainedModel:
        """The model with its meta: ``meta``'s counts, the network's fit, ``scores`` per part."""
        network, gaussian, histogram = self.network, self.gaussian, self.histogram
        cone = dict(self.cone)
        cone_fit = cone.pop("fit")
        history = network.history_
        finite_losses = [v for v in history["validation_loss"] if np.isfinite(v)]
        meta = {
            **meta,
            "network": {
                "hyper_parameters": network.hyper_parameters(),
                "ridge": network.ridge_,
                "n_train": network.n_train_,
                "n_validation": network.n_validation_,
                "steps": int(history["step"][-1]),
                "best_validation_loss": min(finite_losses, default=None),
            },
            "training_curve": {k: history[k] for k in ("step", "train_loss", "validation_loss")},
            "scores": scores,
            "baselines": {
                "gaussian": {**gaussian.params_.to_json(), "train_loss": gaussian.train_loss_},
                "histogram": {
                    "rule": "equal-count bins of finite readings, >= min_count each; -inf, +inf "
                    "own bins; (hits + 0.5) / (labelled + 1)",
                    "min_count": histogram.min_count,
                    "max_bins": histogram.max_bins,
                    "n_bins": int(histogram.edges_.shape[0] - 1),
                },
                "base_rate": {
                    "rule": "per cell over the training readings: (hits + 0.5) / (labelled + 1)"
                },
                "prior": {"probability": 0.5},
                "tuned-cone": {
                    "rule": "fitted to the training labels (sonarcal.models.conefit)",
                    **cone_fit,
                },
            },
            "tuned_cone": cone,
        }
        return TrainedModel(self.grid, self.sensor, network, self.baselines, meta, self.fusion)


def evaluate_model(model: TrainedModel, samples: Samples) -> dict[str, Any]:
    """Brier, log-loss and ECE of the network and each baseline on ``samples``.

    Returns:
        ``{"n_samples", "n_labels", "models": {name: {"brier", "log_loss", "ece", "in_beam":
        {"brier", "log_loss", "ece", "n_labels"}}}, "per_range_bin": [{"range", "low", "high",
        "n_samples", "n_labels", "models": {name: {"brier", "log_loss", "ece"} or None}}]}``;
        ``in_beam`` counts the labelled cells in the samples' field of view.

    Raises:
        InputError: the samples' grid differs from the model's, or they hold no labels.
    """
    if samples.grid != model.grid:
        raise InputError(
            f"the samples use a {samples.grid.cells}×{samples.grid.cells} grid at "
            f"{samples.grid.resolution} m but the model a {model.grid.cells}×{model.grid.cells} "
            f"grid at {model.grid.resolution} m; extract with the model's --cells and --resolution"
        )
    _check_labels(samples, "the samples")
    return _report(
        model, len(samples), samples.n_labels, _accumulate(model, samples, RANGE_BINS + 2)
    )


def evaluate_table(model: TrainedModel, table: LabelTable) -> dict[str, Any]:
    """:func:`evaluate_model` on the samples a :class:`LabelTable` sums (equal up to rounding)."""
    models = model.models()
    n_bins = RANGE_BINS + 2
    scores = {name: ScoreAccumulator(n_bins) for name in models}
    in_beam = {name: ScoreAccumulator() for name in models}
    beam = in_beam_cells(table.grid, table.sensor)[None]
    groups = range_bin_index(table.ranges, model.sensor)
    sample_count = np.bincount(groups, weights=table.samples, minlength=n_bins).astype(np.int64)
    whole = np.zeros_like(groups)
    for name, predictor in models.items():
        probabilities = predictor.predict(table.ranges)
        scores[name].add_counts(probabilities, table.labelled, table.hits, groups)
        in_beam[name].add_counts(probabilities, table.labelled * beam, table.hits * beam, whole)
    return _report(model, table.n_samples, table.n_labels, (scores, in_beam, sample_count))


Accumulated = tuple[dict[str, ScoreAccumulator], dict[str, ScoreAccumulator], NDArray[np.int64]]


def _report(
    model: TrainedModel, n_samples: int, n_labels: int, sums: Accumulated
) -> dict[str, Any]:
    scores, in_beam, sample_count = sums
    per_bin = []
    for k, info in enumerate(range_bins(model.sensor)):
        labels = scores["network"].score(k).n_labels
        per_bin.append(
            {
                **info,
                "n_samples": int(sample_count[k]),
                "n_labels": labels,
                "models": {
                    name: (acc.score(k).to_json() if labels else None)
                    for name, acc in scores.items()
                },
            }
        )
    return {
        "n_samples": n_samples,
        "n_labels": n_labels,
        "models": {
            name: {**acc.score().to_json(), "in_beam": in_beam[name].score().to_json(count=True)}
            for name, acc in scores.items()
        },
        "per_range_bin": per_bin,
    }


def _accumulate(model: TrainedModel, samples: Samples, n_bins: int) -> Accumulated:
    """Per model: score sums by range bin and in the beam; samples per range bin (n_bins,)."""
    models = model.models()
    scores = {name: ScoreAccumulator(n_bins) for name in models}
    in_beam = {name: ScoreAccumulator() for name in models}
    beam = in_beam_cells(samples.grid, samples.sensor)
    sample_count = np.zeros(n_bins, dtype=np.int64)
    for start in range(0, len(samples), _CHUNK):
        part = slice(start, start + _CHUNK)
        ranges, labels = samples.ranges[part], samples.labels[part]
        beam_labels = np.where(beam, labels, np.int8(UNKNOWN))
        groups = range_bin_index(ranges, model.sensor)
        sample_count += np.bincount(groups, minlength=n_bins)
        for name, predictor in models.items():
            probabilities = predictor.predict(ranges)
            scores[name].add(probabilities, labels, groups)
            in_beam[name].add(probabilities, beam_labels)
    return scores, in_beam, sample_count
