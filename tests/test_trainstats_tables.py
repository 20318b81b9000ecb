"""Training statistics' tables: one pass over the entries gives each part's table, and pooled
tables are the table of the union (what train's fusion mask is learned from); statistics files
round trip, format 1 included, and inconsistent ones are refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sonarcal.core.grid import Grid
from sonarcal.core.npzfile import read_npz, write_npz
from sonarcal.core.samples import Samples, SensorLimits
from sonarcal.core.trainstats import (
    LabelTable,
    TrainingStats,
    load_stats,
    merge_stats,
    save_stats,
    split_blocks,
)
from sonarcal.errors import InputError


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


def _stats_equal(a: TrainingStats, b: TrainingStats) -> None:
    for name in ("ranges", "block_stamps", "block_samples", "keys", "labelled", "hits"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.reading_samples, b.reading_samples)


def test_statistics_files_round_trip_with_narrow_counts_and_key_steps(tmp_path: Path) -> None:
    stats = merge_stats([TrainingStats.from_samples(_samples(seed=s)) for s in (1, 2)])
    assert np.all(np.diff(stats.keys) > 0)  # a merge keeps the keys ascending
    save_stats(tmp_path / "s.npz", stats, meta={}, force=False)
    with np.load(tmp_path / "s.npz") as stored:
        assert stored["labelled"].dtype == np.int32
        assert stored["hits"].dtype == np.int32
        np.testing.assert_array_equal(np.cumsum(stored["entry_steps"]), stats.keys)
    loaded = load_stats(tmp_path / "s.npz")
    _stats_equal(loaded, stats)
    assert loaded.keys.dtype == np.int64
    assert loaded.labelled.dtype == np.int32  # as stored: widening would copy them
    mixed = merge_stats([loaded, TrainingStats.from_samples(_samples(seed=3))])
    parts = split_blocks(mixed, 0.2, 0.2)
    exact = merge_stats([stats, TrainingStats.from_samples(_samples(seed=3))]).tables(parts)
    for name, table in mixed.tables(parts).items():
        _same(table, exact[name])


def test_format_1_statistics_files_are_read(tmp_path: Path) -> None:
    stats = TrainingStats.from_samples(_samples())
    save_stats(tmp_path / "v2.npz", stats, meta={}, force=False)
    arrays, meta = read_npz(tmp_path / "v2.npz", kind="stats", max_version=2)
    u, c = stats.ranges.shape[0], stats.grid.cells**2
    arrays["entries"] = np.stack([stats.keys // (u * c), stats.keys // c % u, stats.keys % c], 1)
    del arrays["entry_steps"]
    write_npz(tmp_path / "v1.npz", arrays, {**meta, "format_version": 1}, force=False)
    _stats_equal(load_stats(tmp_path / "v1.npz"), stats)
    arrays["entries"][0, 2] = c  # a cell outside the grid
    write_npz(tmp_path / "bad.npz", arrays, {**meta, "format_version": 1}, force=False)
    with pytest.raises(InputError, match="inconsistent"):
        load_stats(tmp_path / "bad.npz")


def test_statistics_with_keys_out_of_order_are_refused(tmp_path: Path) -> None:
    stats = TrainingStats.from_samples(_samples())
    save_stats(tmp_path / "s.npz", stats, meta={}, force=False)
    arrays, meta = read_npz(tmp_path / "s.npz", kind="stats", max_version=2)
    arrays["entry_steps"][1] = -arrays["entry_steps"][1]
    write_npz(tmp_path / "bad.npz", arrays, meta, force=False)
    with pytest.raises(InputError, match="inconsistent"):
        load_stats(tmp_path / "bad.npz")
