"""``sonarcal info`` of the ``.npz`` kinds: a samples file's counts and label statistics, a model
file's hyper-parameters, training data and scores (:mod:`~sonarcal.report.description`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.samples import FREE, HIT, UNKNOWN, Samples, load_samples
from ..models.evaluation import range_bin_index, range_bins
from ..models.modelfile import load_model
from .description import (
    LabelCounts,
    ModelDescription,
    RangeBin,
    RangeSpread,
    SamplesDescription,
    TrainingData,
)


def describe_samples(path: Path) -> SamplesDescription:
    """Counts and label statistics of a samples file."""
    samples = load_samples(path)
    labels = samples.labels
    s = samples.ranges.astype(np.float64)
    finite = s[np.isfinite(s)]
    meta = samples.meta
    return SamplesDescription(
        path=str(path),
        format_version=meta.get("format_version"),
        sonarcal_version=meta.get("sonarcal_version"),
        samples=len(samples),
        grid=samples.grid,
        sensor=samples.sensor,
        labels=_label_counts(samples),
        samples_with_hit=int((labels == HIT).any(axis=(1, 2)).sum()),
        no_echo=int(np.count_nonzero(s == np.inf)),
        too_close=int(np.count_nonzero(s == -np.inf)),
        ranges_m=None
        if finite.size == 0
        else RangeSpread(
            min=float(finite.min()), median=float(np.median(finite)), max=float(finite.max())
        ),
        time_span_s=float(samples.stamps.max() - samples.stamps.min()) if len(samples) else 0.0,
        per_range_bin=_range_bins(samples),
        sources=meta.get("sources", []),
        options=meta.get("options", {}),
        damage=meta.get("damage"),
    )


def _label_counts(samples: Samples) -> LabelCounts:
    """The samples' free, hit and unknown cells, and how many of them are labelled."""
    labels = samples.labels
    labelled = labels != UNKNOWN
    per_sample = labelled.sum(axis=(1, 2))
    n_free, n_hit = int((labels == FREE).sum()), int((labels == HIT).sum())
    return LabelCounts(
        free=n_free,
        hit=n_hit,
        unknown=int(labels.size - n_free - n_hit),
        labelled_fraction=float(labelled.mean()) if labels.size else 0.0,
        hit_fraction_of_labelled=n_hit / max(n_free + n_hit, 1),
        per_sample_mean=float(per_sample.mean()) if len(samples) else 0.0,
        per_sample_max=int(per_sample.max()) if len(samples) else 0,
    )


def _range_bins(samples: Samples) -> tuple[RangeBin, ...]:
    """Samples, free and hit labels per range bin (:func:`~sonarcal.models.training.range_bins`)."""
    free, hit = samples.labels == FREE, samples.labels == HIT
    groups = range_bin_index(samples.ranges.astype(np.float64), samples.sensor)
    return tuple(
        RangeBin(
            range=span.range,
            samples=int((groups == k).sum()),
            free=int(free[groups == k].sum()),
            hit=int(hit[groups == k].sum()),
        )
        for k, span in enumerate(range_bins(samples.sensor))
    )


def describe_model(path: Path) -> ModelDescription:
    """Hyper-parameters, training data and scores of a model file."""
    model = load_model(path)
    meta = model.meta
    net = meta.get("network", {})
    return ModelDescription(
        path=str(path),
        format_version=meta.get("format_version"),
        sonarcal_version=meta.get("sonarcal_version"),
        grid=model.grid,
        sensor=model.sensor,
        hyper_parameters=net.get("hyper_parameters", {}),
        ridge=net.get("ridge"),
        steps=net.get("steps"),
        training_data=TrainingData(
            samples=meta.get("n_samples"),
            labelled_cells=meta.get("n_labels"),
            training_samples=net.get("n_train"),
            validation_samples=net.get("n_validation"),
            test_samples=meta.get("n_test"),
            samples_sha256=meta.get("samples_sha256"),
            seed=meta.get("seed"),
        ),
        transducers=meta.get("transducers", []),
        scores=meta.get("scores", {}),
        baselines=meta.get("baselines", {}),
        adaptation=meta.get("adaptation"),
    )
