"""``sonarcal info`` of the ``.npz`` kinds: a samples file's counts and label statistics, a model
file's hyper-parameters, training data and scores, a statistics file's blocks and counts, a maps
file's arrays (:mod:`~sonarcal.report.description`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.npzfile import MAPS_FORMAT_VERSION, read_npz
from ..core.samples import FREE, HIT, UNKNOWN, Samples, load_samples
from ..core.trainstats import FORMAT_VERSION as STATS_FORMAT_VERSION
from ..core.trainstats import load_stats
from ..models.evaluation import range_bin_index, range_bins
from ..models.modelfile import load_model
from .description import (
    LabelCounts,
    MapArray,
    MapsDescription,
    ModelDescription,
    RangeBin,
    RangeSpread,
    SamplesDescription,
    StatsDescription,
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


def describe_stats(path: Path) -> StatsDescription:
    """Samples, readings, ranges, blocks and labels of a statistics file."""
    stats = load_stats(path)
    _, meta = read_npz(path, kind="stats", max_version=STATS_FORMAT_VERSION, meta_only=True)
    counts = meta.get("counts", {})
    hits = int(stats.hits.sum())
    stamps = stats.block_stamps
    return StatsDescription(
        path=str(path),
        format_version=meta.get("format_version"),
        sonarcal_version=meta.get("sonarcal_version"),
        samples=stats.n_samples,
        readings=counts.get("readings"),
        distinct_ranges=int(stats.ranges.shape[0]),
        blocks=int(stats.block_samples.shape[0]),
        free_labels=int(stats.labelled.sum()) - hits,
        hit_labels=hits,
        time_span_s=float(stamps.max() - stamps.min()) if stamps.size else 0.0,
        grid=stats.grid,
        sensor=stats.sensor,
        max_shift_m=stats.max_shift_m,
        transducers=[t.to_json() for t in stats.transducers],
        sources=meta.get("sources", []),
        counts=counts,
        options=meta.get("options", {}),
        damage=meta.get("damage"),
    )


def describe_maps(path: Path) -> MapsDescription:
    """The arrays, cell size, origin and meta of a maps file (``convert --npz``)."""
    arrays, meta = read_npz(path, kind="maps", max_version=MAPS_FORMAT_VERSION)
    origin = arrays.get("odom_origin")
    return MapsDescription(
        path=str(path),
        format_version=meta.get("format_version"),
        sonarcal_version=meta.get("sonarcal_version"),
        arrays=tuple(
            MapArray(name, tuple(int(n) for n in a.shape), str(a.dtype))
            for name, a in sorted(arrays.items())
        ),
        resolution=meta.get("resolution"),
        origin=None
        if origin is None or origin.shape != (2,)
        else (float(origin[0]), float(origin[1])),
        odom_frame=meta.get("odom_frame"),
        body_frame=meta.get("body_frame"),
        local_cells=meta.get("local_cells"),
        converted=meta.get("converted"),
        options=meta.get("options", {}),
        ground_truth=meta.get("ground_truth"),
    )
