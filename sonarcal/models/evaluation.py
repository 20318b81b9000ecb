"""The evaluation report as ``sonarcal evaluate`` prints it and ``train`` stores its scores.

:func:`evaluate_model` scores a trained model on any samples set, :func:`evaluate_table` on the
samples a :class:`~sonarcal.core.trainstats.LabelTable` sums: Brier, log-loss and ECE
(:mod:`sonarcal.models.metrics`) of the network and each baseline, overall, in the beam
(:mod:`sonarcal.models.fieldofview`) and per range bin. Range bins: ``RANGE_BINS`` equal-width bins
over the model's ``[min_range, max_range]``, then ``-inf`` (too close) and ``+inf`` (no echo).

The report is a frozen :class:`Evaluation`; ``evaluate --json`` prints :meth:`Evaluation.to_json`
and a model file's ``meta["scores"]`` stores :meth:`Evaluation.models_json` per part, which
:func:`scores_from_json` reads back.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.samples import UNKNOWN, Samples, SensorLimits
from ..core.trainstats import LabelTable
from ..errors import InputError
from .fieldofview import in_beam_cells
from .metrics import Score, ScoreAccumulator
from .modelfile import TrainedModel

RANGE_BINS = 5
_CHUNK = 4096


@dataclass(frozen=True)
class ModelScores:
    """One model's scores over every labelled cell, and over those in the beam (``in_beam``,
    NaN scores when the beam holds no label)."""

    brier: float
    log_loss: float
    ece: float
    in_beam: Score

    def to_json(self) -> dict[str, Any]:
        """``{"brier", "log_loss", "ece", "in_beam": {"brier", "log_loss", "ece", "n_labels"}}``."""
        out: dict[str, Any] = {"brier": self.brier, "log_loss": self.log_loss, "ece": self.ece}
        return {**out, "in_beam": self.in_beam.to_json(count=True)}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> ModelScores:
        """The scores :meth:`to_json` wrote (as a model file's meta stores them)."""
        beam = data["in_beam"]
        in_beam = Score(beam["n_labels"], beam["brier"], beam["log_loss"], beam["ece"])
        return cls(data["brier"], data["log_loss"], data["ece"], in_beam)


@dataclass(frozen=True)
class RangeBinScores:
    """One range bin: its name, limits (m; ``±inf`` for the too-close and no-echo bins), samples,
    labelled cells and each model's scores (None when the bin holds no label)."""

    range: str
    low: float
    high: float
    n_samples: int
    n_labels: int
    models: dict[str, Score | None]

    def to_json(self) -> dict[str, Any]:
        """``{"range", "low", "high", "n_samples", "n_labels", "models": {name: {"brier",
        "log_loss", "ece"} or None}}``."""
        models = {name: None if s is None else s.to_json() for name, s in self.models.items()}
        return {
            "range": self.range,
            "low": self.low,
            "high": self.high,
            "n_samples": self.n_samples,
            "n_labels": self.n_labels,
            "models": models,
        }


@dataclass(frozen=True)
class Evaluation:
    """A model and its baselines scored on ``n_samples`` samples holding ``n_labels`` labelled
    cells: per model (network first, then the baselines) and per range bin."""

    n_samples: int
    n_labels: int
    models: dict[str, ModelScores]
    per_range_bin: tuple[RangeBinScores, ...]

    def models_json(self) -> dict[str, Any]:
        """``{name: ModelScores.to_json()}``: what a model file's ``meta["scores"]`` stores."""
        return {name: scores.to_json() for name, scores in self.models.items()}

    def to_json(self) -> dict[str, Any]:
        """``{"n_samples", "n_labels", "models", "per_range_bin": [...]}`` (``evaluate --json``)."""
        return {
            "n_samples": self.n_samples,
            "n_labels": self.n_labels,
            "models": self.models_json(),
            "per_range_bin": [row.to_json() for row in self.per_range_bin],
        }


def scores_from_json(data: Mapping[str, Any] | None) -> dict[str, ModelScores] | None:
    """A stored ``meta["scores"][part]`` (None: the part held no labels) as typed scores."""
    if data is None:
        return None
    return {name: ModelScores.from_json(scores) for name, scores in data.items()}


@dataclass(frozen=True)
class RangeBinSpan:
    """One bin of the per-range-bin report: its name and limits, metres (``±inf`` for the
    too-close and no-echo bins)."""

    range: str
    low: float
    high: float


def range_bins(sensor: SensorLimits) -> tuple[RangeBinSpan, ...]:
    """The per-range-bin report's bins: :data:`RANGE_BINS` equal spans of the sensor's limits,
    then too close and no echo (the order of :func:`range_bin_index`)."""
    edges = np.linspace(sensor.min_range, sensor.max_range, RANGE_BINS + 1)
    spans = [
        RangeBinSpan(f"{lo:.2f}–{hi:.2f} m", float(lo), float(hi))
        for lo, hi in itertools.pairwise(edges)
    ]
    inf = float("inf")
    return (*spans, RangeBinSpan("too close", -inf, -inf), RangeBinSpan("no echo", inf, inf))


def range_bin_index(ranges: NDArray[np.floating], sensor: SensorLimits) -> NDArray[np.int64]:
    """(n,) bin of each reading in :func:`range_bins` order (finite readings clipped to limits)."""
    s = np.asarray(ranges, dtype=np.float64)
    span = sensor.max_range - sensor.min_range
    finite = np.floor((np.where(np.isfinite(s), s, 0.0) - sensor.min_range) / span * RANGE_BINS)
    finite = np.clip(finite, 0, RANGE_BINS - 1).astype(np.int64)
    return np.where(np.isfinite(s), finite, np.where(s > 0, RANGE_BINS + 1, RANGE_BINS))


def check_labels(samples: Samples, what: str) -> None:
    """Refuse samples without a labelled cell (``what`` names them in the message)."""
    if samples.n_labels == 0:
        raise InputError(
            f"{what} hold no labelled cells (every label is -1 unknown); "
            "nothing to train or score — check the contact topic when extracting"
        )


def evaluate_model(model: TrainedModel, samples: Samples) -> Evaluation:
    """Brier, log-loss and ECE of the network and each baseline on ``samples``, overall, in the
    beam (the labelled cells in the samples' field of view) and per range bin.

    Raises:
        InputError: the samples' grid differs from the model's, or they hold no labels.
    """
    if samples.grid != model.grid:
        raise InputError(
            f"the samples use a {samples.grid.cells}×{samples.grid.cells} grid at "
            f"{samples.grid.resolution} m but the model a {model.grid.cells}×{model.grid.cells} "
            f"grid at {model.grid.resolution} m; extract with the model's --cells and --resolution"
        )
    check_labels(samples, "the samples")
    return _report(
        model, len(samples), samples.n_labels, _accumulate(model, samples, RANGE_BINS + 2)
    )


def evaluate_table(model: TrainedModel, table: LabelTable) -> Evaluation:
    """:func:`evaluate_model` on the samples a :class:`LabelTable` sums (equal up to rounding)."""
    models = model.models()
    n_bins = RANGE_BINS + 2
    scores = {name: ScoreAccumulator(n_bins) for name in models}
    in_beam = {name: ScoreAccumulator() for name in models}
    groups = range_bin_index(table.ranges, model.sensor)
    sample_count = np.bincount(groups, weights=table.samples, minlength=n_bins).astype(np.int64)
    whole = np.zeros_like(groups)
    beam = in_beam_cells(table.grid, table.sensor).reshape(-1)  # the cells outside add nothing
    rows = groups.shape[0]
    beam_labelled = table.labelled.reshape(rows, beam.size)[:, beam]
    beam_hits = table.hits.reshape(rows, beam.size)[:, beam]
    for name, predictor in models.items():
        probabilities = predictor.predict(table.ranges)
        scores[name].add_counts(probabilities, table.labelled, table.hits, groups)
        in_beam_p = probabilities.reshape(rows, beam.size)[:, beam]
        in_beam[name].add_counts(in_beam_p, beam_labelled, beam_hits, whole)
    return _report(model, table.n_samples, table.n_labels, (scores, in_beam, sample_count))


Accumulated = tuple[dict[str, ScoreAccumulator], dict[str, ScoreAccumulator], NDArray[np.int64]]


def _report(model: TrainedModel, n_samples: int, n_labels: int, sums: Accumulated) -> Evaluation:
    scores, in_beam, sample_count = sums
    per_bin = []
    for k, span in enumerate(range_bins(model.sensor)):
        labels = scores["network"].score(k).n_labels
        per_bin.append(
            RangeBinScores(
                span.range,
                span.low,
                span.high,
                n_samples=int(sample_count[k]),
                n_labels=labels,
                models={name: (acc.score(k) if labels else None) for name, acc in scores.items()},
            )
        )
    models = {}
    for name, acc in scores.items():
        overall = acc.score()
        models[name] = ModelScores(
            overall.brier, overall.log_loss, overall.ece, in_beam[name].score()
        )
    return Evaluation(n_samples, n_labels, models, tuple(per_bin))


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
