"""Training statistics' tables: one pass over the entries gives each part's table, and pooled
tables are the table of the union (what train's fusion mask is learned from)."""

from __future__ import annotations

import numpy as np
import pytest

from sonarcal.core.grid import Grid
from sonarcal.core.samples import Samples, SensorLimits
from sonarcal.core.trainstats import LabelTable, TrainingStats, split_blocks


def _samples(n: int = 400, seed: int = 3) -> Samples:
    draw = np.random.default_rng(seed)
    ranges = draw.choice([0.5, 0.8, 1.2, 2.0, np.inf], n).astype(np.float32)
    labels = draw.choice([-1, 0, 1], (n, 4, 4), p=[0.5, 0.4, 0.1]).astype(np.int8)
    return Samples(ranges, labels, np.arange(float(n)), Grid(4, 0.25), SensorLimits(0.15, 5.0))


def _same(a: LabelTable, b: LabelTable) -> None:
    for name in ("ranges", "samples", "labelled", "hits"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_each_parts_table_is_the_table_of_its_samples() -> None:
    samples = _samples()
    stats = TrainingStats.from_samples(samples)
    parts = split_blocks(stats, 0.2, 0.2)
    tables = stats.tables(parts)
    edges = np.cumsum(stats.block_samples)
    order = np.argsort(samples.stamps, kind="stable")
    for name, blocks in parts.items():
        first = np.concatenate([[0], edges[:-1]])[blocks]
        rows = np.concatenate([order[a:b] for a, b in zip(first, edges[blocks], strict=True)])
        _same(tables[name], LabelTable.from_samples(samples.select(rows)))
    assert sum(t.n_labels for t in tables.values()) == samples.n_labels


def test_pooled_tables_are_the_table_of_their_union() -> None:
    samples = _samples()
    stats = TrainingStats.from_samples(samples)
    parts = split_blocks(stats, 0.2, 0.2)
    tables = stats.tables(parts)
    fitted = stats.tables({"fitted": parts["training"] | parts["validation"]})["fitted"]
    _same(LabelTable.pooled([tables["training"], tables["validation"]]), fitted)


def test_overlapping_parts_are_refused() -> None:
    stats = TrainingStats.from_samples(_samples())
    every = np.ones(stats.block_samples.shape[0], dtype=bool)
    with pytest.raises(ValueError, match="disjoint"):
        stats.tables({"a": every, "b": every})
