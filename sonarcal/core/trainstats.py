"""Statistics files (``meta.kind = "stats"``): the additive training statistics of a samples set.

Every model ``train`` fits, and every score it reports, depends on a sample only through its
reading and its labels, so a set of samples is summarised without loss by, per distinct reading
``u`` and cell ``c``: the labelled count ``N_uc``, the hit count ``K_uc`` and the samples per
reading ``n_u`` (a :class:`LabelTable`). What does not add up is the time split (validation and
test are the *last* samples by stamp), so a statistics file keeps its tables per **block** of
consecutive samples of one recording, with the block's first and last stamp:

- each recording's samples (in stamp order) are cut at the default split's edges (the last 20 % is
  the test part, the last 20 % of the rest validation) and at every 5 % of the recording, so at most
  22 blocks per recording;
- ``train`` orders the blocks of every file by stamp and moves each split edge to the nearest block
  edge: for one recording and the default fractions the split is the samples' exactly; otherwise a
  part is off by at most half a block (2.5 % of one recording) and a part's samples are whole
  blocks (blocks of different robots that overlap in time are ordered by their first stamp);
- readings are rounded to :data:`RANGE_STEP_M` (1 mm): exact for sensors that report whole
  millimetres or coarser (ROS Range drivers, the simulator); ``meta.max_shift_m`` records the
  largest shift, else.

Merging statistics files concatenates their blocks (exact: the tables hold integer counts).
Arrays: ``ranges`` (U,) float32 metres (±inf kept), ``block_stamps`` (B, 2) float64 s,
``block_samples`` (B,) int64, ``keys`` (E,) int64 strictly ascending, each entry's
``(block · U + reading) · C + cell`` (C cells of the grid; a block's entries are contiguous) with
``labelled`` and ``hits`` (E,) int32 or int64 (as a file stores them), ``reading_samples`` (R, 3)
int64 ``[block, reading, n]``.

On disk (format 2) the keys are stored as their steps (``entry_steps``: the first key, then the
differences) and the counts in the narrowest of int32 / int64 that holds them: 10 M samples'
statistics inflate to 93 MB instead of 232 MB and load in a quarter of the time (format 1 stored
``entries`` (E, 3) ``[block, reading, cell]`` and int64 counts; it is still read).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._version import __version__
from ..errors import InputError
from .grid import Grid
from .inputs import repeated
from .npzfile import KINDS, npz_kind, npz_meta, read_npz, write_npz
from .samples import HIT, Samples, SensorLimits, Transducer, file_sha256, load_samples

FORMAT_VERSION = 2
RANGE_STEP_M = 0.001
BLOCKS_PER_RECORDING = 20
DEFAULT_FRACTION = 0.2  # train's default test and validation fractions
IntArray = NDArray[np.int64]
CountArray = NDArray[np.int32] | NDArray[np.int64]  # int32 as stored when the counts fit
_ENTRIES_PER_PASS = 1 << 20  # entries summed per bincount: temporaries of 8 MB, not of every entry
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LabelTable:
    """Per distinct reading: ``ranges`` (U,) metres, ``samples`` (U,), ``labelled`` and ``hits``
    (U, cells, cells) counts (float64 holding integers: sums of them are exact)."""

    ranges: FloatArray
    samples: FloatArray
    labelled: FloatArray
    hits: FloatArray
    grid: Grid
    sensor: SensorLimits

    @property
    def n_samples(self) -> int:
        return round(float(self.samples.sum()))

    @property
    def n_labels(self) -> int:
        return round(float(self.labelled.sum()))

    @classmethod
    def from_samples(cls, samples: Samples) -> LabelTable:
        """The table of ``samples`` (their readings exactly, not rounded)."""
        ranges, inverse = np.unique(samples.ranges.astype(np.float64), return_inverse=True)
        labels = samples.labels
        shape = (ranges.shape[0], *labels.shape[1:])
        labelled, hits = np.zeros(shape), np.zeros(shape)
        np.add.at(labelled, inverse, labels >= 0)
        np.add.at(hits, inverse, labels == HIT)
        counts = np.bincount(inverse, minlength=ranges.shape[0]).astype(np.float64)
        return cls(ranges, counts, labelled, hits, samples.grid, samples.sensor)

    @classmethod
    def pooled(cls, tables: Sequence[LabelTable]) -> LabelTable:
        """The tables' counts summed per reading (same grid; the first's sensor limits)."""
        ranges, inverse = np.unique(np.concatenate([t.ranges for t in tables]), return_inverse=True)
        shape = (ranges.shape[0], *tables[0].labelled.shape[1:])
        samples, labelled, hits = np.zeros(ranges.shape[0]), np.zeros(shape), np.zeros(shape)
        start = 0
        for table in tables:
            rows = inverse[start : start + table.ranges.shape[0]]
            start += table.ranges.shape[0]
            samples[rows] += table.samples  # rows distinct within one table
            labelled[rows] += table.labelled
            hits[rows] += table.hits
        return cls(ranges, samples, labelled, hits, tables[0].grid, tables[0].sensor)


def rounded(ranges: NDArray[np.floating]) -> NDArray[np.float32]:
    """(n,) readings on the :data:`RANGE_STEP_M` lattice, float32 (±inf kept)."""
    r = np.asarray(ranges, dtype=np.float64)
    out = np.where(np.isfinite(r), np.round(r / RANGE_STEP_M) * RANGE_STEP_M, r)
    return out.astype(np.float32)


def block_edges(n: int) -> IntArray:
    """Sample indices (ascending, from 0 to ``n``) where one recording's blocks begin and end."""
    test = n - round(DEFAULT_FRACTION * n)
    validation = test - round(DEFAULT_FRACTION * test)
    even = np.round(np.linspace(0, n, BLOCKS_PER_RECORDING + 1)).astype(np.int64)
    return np.unique(np.concatenate([even, [validation, test]])).astype(np.int64)


@dataclass(frozen=True)
class TrainingStats:
    """Blocks of label tables (see the module docstring for the arrays)."""

    ranges: NDArray[np.float32]
    block_stamps: FloatArray
    block_samples: IntArray
    keys: IntArray
    labelled: CountArray
    hits: CountArray
    reading_samples: IntArray
    grid: Grid
    sensor: SensorLimits
    max_shift_m: float = 0.0
    transducers: tuple[Transducer, ...] = ()  # the transducers that made the samples, if known

    @property
    def n_samples(self) -> int:
        return int(self.block_samples.sum())

    @classmethod
    def from_samples(cls, samples: Samples) -> TrainingStats:
        """One recording's statistics: ``samples`` in stamp order cut into blocks."""
        order = np.argsort(samples.stamps, kind="stable")
        on_lattice = rounded(samples.ranges[order])
        ranges, reading = np.unique(on_lattice, return_inverse=True)
        edges = block_edges(len(samples))
        block = np.searchsorted(edges, np.arange(len(samples)), side="right") - 1
        stamps = samples.stamps[order]
        first, last = edges[:-1], edges[1:] - 1
        cells = samples.grid.cells**2
        flat = samples.labels[order].reshape(len(samples), cells)
        row, cell = np.nonzero(flat >= 0)
        unique, inverse = np.unique(
            (block[row] * ranges.shape[0] + reading[row]) * cells + cell, return_inverse=True
        )
        labelled = np.bincount(inverse).astype(np.int64)
        hits = np.bincount(inverse, weights=flat[row, cell] == HIT).astype(np.int64)
        per_reading, counts = np.unique(block * ranges.shape[0] + reading, return_counts=True)
        finite = np.isfinite(on_lattice)
        shift = np.abs(on_lattice[finite].astype(np.float64) - samples.ranges[order][finite])
        return cls(
            ranges,
            np.stack([stamps[first], stamps[last]], axis=1),
            np.diff(edges),
            unique,
            labelled,
            hits,
            np.stack([*np.divmod(per_reading, ranges.shape[0]), counts], axis=1),
            samples.grid,
            samples.sensor,
            float(np.max(shift, initial=0.0)),
            samples.transducers,
        )

    def tables(self, parts: Mapping[str, NDArray[np.bool_]]) -> dict[str, LabelTable]:
        """The summed table of each part's blocks (name -> (B,) True in its blocks; the parts
        disjoint), in one pass over the entries (readings without a sample in a part are left
        out of its table)."""
        u, cells = self.ranges.shape[0], self.grid.cells
        size = u * cells * cells
        owner = np.full(self.block_samples.shape[0], len(parts), dtype=np.int64)
        for index, blocks in enumerate(parts.values()):
            if np.any(blocks & (owner < len(parts))):
                raise ValueError("the parts of the statistics must be disjoint")
            owner[blocks] = index
        labelled, hits = np.zeros((len(parts), size)), np.zeros((len(parts), size))
        for part, first, last in self._entry_runs(owner):
            if part == len(parts):
                continue  # blocks in no part
            for lo in range(first, last, _ENTRIES_PER_PASS):
                hi = min(lo + _ENTRIES_PER_PASS, last)
                cell = self.keys[lo:hi] % size  # reading · C + cell
                labelled[part] += np.bincount(cell, self.labelled[lo:hi], minlength=size)
                hits[part] += np.bincount(cell, self.hits[lo:hi], minlength=size)
        rows = owner[self.reading_samples[:, 0]] * u + self.reading_samples[:, 1]
        samples = np.bincount(
            rows, weights=self.reading_samples[:, 2], minlength=(len(parts) + 1) * u
        ).reshape(-1, u)
        ranges = self.ranges.astype(np.float64)
        shape = (u, cells, cells)
        made = {}
        for index, name in enumerate(parts):
            seen = samples[index] > 0
            made[name] = LabelTable(
                ranges[seen],
                samples[index][seen],
                labelled[index].reshape(shape)[seen],
                hits[index].reshape(shape)[seen],
                self.grid,
                self.sensor,
            )
        return made

    def _entry_runs(self, owner: IntArray) -> list[tuple[int, int, int]]:
        """``(owner, first, last)`` per run of consecutive blocks with one owner: the entries
        ``[first, last)`` (the keys ascend, so a block's entries are contiguous)."""
        size = self.ranges.shape[0] * self.grid.cells**2
        n = owner.shape[0]
        starts = np.searchsorted(self.keys, np.arange(n + 1, dtype=np.int64) * size)
        edges = [0, *(np.flatnonzero(np.diff(owner)) + 1).tolist(), n]
        return [(int(owner[a]), int(starts[a]), int(starts[b])) for a, b in pairwise(edges)]


def _nearest_edge(cumulative: IntArray, target: int) -> int:
    """Index into ``cumulative`` (ascending block ends, from 0) nearest ``target`` (ties: lower)."""
    return int(np.argmin(np.abs(cumulative - target)))


def split_blocks(
    stats: TrainingStats, test_fraction: float, validation_fraction: float
) -> dict[str, NDArray[np.bool_]]:
    """(B,) masks of the ``training``, ``validation`` and ``test`` blocks: blocks in stamp order,
    each split edge (the samples' time split: the last ``round(f·n)``) moved to the nearest block
    edge."""
    order = np.lexsort((np.arange(stats.block_samples.shape[0]), *stats.block_stamps.T[::-1]))
    cumulative = np.concatenate([[0], np.cumsum(stats.block_samples[order])])
    n = int(cumulative[-1])
    test_edge = _nearest_edge(cumulative, n - round(test_fraction * n))
    fitted = int(cumulative[test_edge])
    val_edge = _nearest_edge(
        cumulative[: test_edge + 1], fitted - round(validation_fraction * fitted)
    )
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    return {
        "training": rank < val_edge,
        "validation": (rank >= val_edge) & (rank < test_edge),
        "test": rank >= test_edge,
    }


def merge_stats(parts: list[TrainingStats]) -> TrainingStats:
    """The blocks of every part, in order; limits widened to cover all (field of view: the first's).

    Raises:
        InputError: the parts use different grids.
    """
    first = parts[0]
    if len(parts) == 1:
        return first
    for part in parts[1:]:
        if part.grid != first.grid:
            raise InputError(
                f"statistics of a {part.grid.cells}×{part.grid.cells} grid at "
                f"{part.grid.resolution} m cannot merge with a {first.grid.cells}×"
                f"{first.grid.cells} grid at {first.grid.resolution} m"
            )
    ranges, inverse = np.unique(np.concatenate([p.ranges for p in parts]), return_inverse=True)
    offsets = np.cumsum([0, *(p.ranges.shape[0] for p in parts)])
    blocks = np.cumsum([0, *(p.block_samples.shape[0] for p in parts)])

    cells = first.grid.cells**2

    def rekey(part: TrainingStats, i: int) -> IntArray:
        block, reading, cell = _split_keys(part)
        reading = inverse[offsets[i] + reading]
        return np.asarray(((block + blocks[i]) * ranges.shape[0] + reading) * cells + cell)

    def renumber(rows: IntArray, i: int) -> IntArray:
        moved = rows.copy()
        moved[:, 0] += blocks[i]
        moved[:, 1] = inverse[offsets[i] + rows[:, 1]]
        return moved

    sensor = SensorLimits(
        min(p.sensor.min_range for p in parts),
        max(p.sensor.max_range for p in parts),
        first.sensor.field_of_view,
    )
    return TrainingStats(
        ranges.astype(np.float32),
        np.concatenate([p.block_stamps for p in parts]),
        np.concatenate([p.block_samples for p in parts]),
        np.concatenate([rekey(p, i) for i, p in enumerate(parts)]),
        np.concatenate([p.labelled for p in parts]),
        np.concatenate([p.hits for p in parts]),
        np.concatenate([renumber(p.reading_samples, i) for i, p in enumerate(parts)]),
        first.grid,
        sensor,
        max(p.max_shift_m for p in parts),
        _merged_transducers([p.transducers for p in parts]),
    )


def _split_keys(stats: TrainingStats) -> tuple[IntArray, IntArray, IntArray]:
    """(E,) block, reading and cell of every entry."""
    cells = stats.grid.cells**2
    rest, cell = np.divmod(stats.keys, cells)
    block, reading = np.divmod(rest, stats.ranges.shape[0])
    return block, reading, cell


def _narrowest(counts: CountArray) -> CountArray:
    """``counts`` as int32 when they fit (smaller to inflate on loading), else int64."""
    fits = counts.size == 0 or (counts.min() >= 0 and counts.max() < 2**31)
    return counts.astype(np.int32) if fits else counts


def _merged_transducers(tables: list[tuple[Transducer, ...]]) -> tuple[Transducer, ...]:
    """Every transducer of ``tables``, once per frame, in order of first appearance."""
    seen: dict[str, Transducer] = {}
    for table in tables:
        for transducer in table:
            seen.setdefault(transducer.frame, transducer)
    return tuple(seen.values())


def save_stats(path: Path, stats: TrainingStats, *, meta: dict[str, Any], force: bool) -> None:
    """Write ``stats`` to ``path`` atomically and deterministically; ``meta`` adds sources etc."""
    full_meta = {
        **meta,
        "kind": "stats",
        "format_version": FORMAT_VERSION,
        "sonarcal_version": __version__,
        "grid": stats.grid.to_json(),
        "sensor": stats.sensor.to_json(),
        "range_step_m": RANGE_STEP_M,
        "max_shift_m": stats.max_shift_m,
        "transducers": [t.to_json() for t in stats.transducers],
    }
    arrays: dict[str, np.ndarray] = {
        "ranges": stats.ranges,
        "block_stamps": stats.block_stamps,
        "block_samples": stats.block_samples,
        "entry_steps": np.diff(stats.keys, prepend=np.int64(0)),
        "labelled": _narrowest(stats.labelled),
        "hits": _narrowest(stats.hits),
        "reading_samples": stats.reading_samples,
    }
    write_npz(path, arrays, full_meta, force=force)


def load_stats(path: Path) -> TrainingStats:
    """Read and check a statistics file; anything malformed is an :class:`InputError`."""
    arrays, meta = read_npz(path, kind="stats", max_version=FORMAT_VERSION)
    entries = ("entries", 2) if meta["format_version"] < 2 else ("entry_steps", 1)
    shapes = {"ranges": 1, "block_stamps": 2, "block_samples": 1, "labelled": 1, "hits": 1}
    shapes |= {"reading_samples": 2, entries[0]: entries[1]}
    for name, ndim in shapes.items():
        if name not in arrays or arrays[name].ndim != ndim:
            raise InputError(f"{path}: statistics file lacks a valid '{name}' array")
    grid = Grid.from_json(meta.get("grid"))
    stats = TrainingStats(
        arrays["ranges"].astype(np.float32, copy=False),
        arrays["block_stamps"].astype(np.float64, copy=False),
        arrays["block_samples"].astype(np.int64, copy=False),
        _keys(path, arrays, grid.cells**2),
        _counts(path, arrays["labelled"]),
        _counts(path, arrays["hits"]),
        arrays["reading_samples"].astype(np.int64, copy=False),
        grid,
        SensorLimits.from_json(meta.get("sensor")),
        float(meta.get("max_shift_m", 0.0)),
        tuple(Transducer.from_json(t) for t in meta.get("transducers", [])),
    )
    _check(path, stats)
    return stats


def _keys(path: Path, arrays: Mapping[str, np.ndarray], cells: int) -> IntArray:
    """(E,) entry keys from a file's ``entry_steps`` (format 2) or ``entries`` (format 1), checked
    ascending and inside the blocks × readings × cells."""
    inconsistent = InputError(f"{path}: statistics file's arrays are inconsistent")
    blocks, readings = arrays["block_samples"].shape[0], arrays["ranges"].shape[0]
    if "entry_steps" in arrays:
        steps = arrays["entry_steps"]
        if steps.size and (steps[0] < 0 or not np.all(steps[1:] > 0)):
            raise inconsistent
        keys = np.cumsum(steps, dtype=np.int64)
    else:
        entries = arrays["entries"].astype(np.int64, copy=False)
        if entries.shape[1:] != (3,) or not np.all(
            (entries >= 0) & (entries < [blocks, readings, cells])
        ):
            raise inconsistent
        keys = (entries[:, 0] * readings + entries[:, 1]) * cells + entries[:, 2]
        if not np.all(np.diff(keys) > 0):
            raise inconsistent
    if keys.size and keys[-1] >= blocks * readings * cells:
        raise inconsistent
    return keys


def _counts(path: Path, counts: np.ndarray) -> CountArray:
    """A file's labelled or hit counts as stored (int32 or int64: widening would copy them)."""
    if counts.dtype not in (np.int32, np.int64):
        raise InputError(f"{path}: statistics file's counts are not int32 or int64")
    return counts


def _check(path: Path, stats: TrainingStats) -> None:
    b, u = stats.block_samples.shape[0], stats.ranges.shape[0]
    ok = (
        stats.block_stamps.shape == (b, 2)
        and stats.labelled.shape == stats.hits.shape == stats.keys.shape
        and stats.reading_samples.shape[1:] == (3,)
        and bool(
            np.all((stats.reading_samples[:, :2] >= 0) & (stats.reading_samples[:, :2] < [b, u]))
        )
        and bool(np.all((stats.hits >= 0) & (stats.hits <= stats.labelled)))
        and not np.isnan(stats.ranges).any()
    )
    if not ok:
        raise InputError(f"{path}: statistics file's arrays are inconsistent")


def file_kind(path: Path) -> str:
    """``"samples"`` or ``"stats"``: what an input of train says it is.

    Raises:
        InputError: not a readable sonarcal samples or statistics file (e.g. a model file).
    """
    kind = npz_kind(path)
    if kind in ("samples", "stats"):
        return kind
    what = f"a sonarcal {kind} file" if kind in KINDS else f"an .npz of kind {kind!r}"
    raise InputError(
        f"{path} is {what}; train takes samples or statistics files (extract, extract --stats)"
    )


def load_training_stats(
    paths: list[Path],
) -> tuple[TrainingStats, list[dict[str, str]], list[str]]:
    """Samples and statistics files merged into one statistics (each samples file is one
    recording), with each input's path, kind and sha256, and a warning if their sensors'
    limits differ (the merged limits cover all: a reading a shorter sensor calls "no echo"
    then trains as "nothing within the longer one's range").

    Raises:
        InputError: an input is neither, or their grids differ.
    """
    parts, sources = [], []
    for path in paths:
        kind = file_kind(path)
        stats = (
            load_stats(path) if kind == "stats" else TrainingStats.from_samples(load_samples(path))
        )
        parts.append(stats)
        sources.append({"path": str(path), "kind": kind, "sha256": file_sha256(path)})
    merged = merge_stats(parts)
    limits = [(p.sensor.min_range, p.sensor.max_range) for p in parts]
    warnings = []
    if len(set(limits)) > 1:
        pairs = zip(paths, limits, strict=True)
        each = ", ".join(f"{path}: {lo:g}–{hi:g} m" for path, (lo, hi) in pairs)
        warnings.append(
            f"the inputs' sensors report different limits ({each}); the model is trained for "
            f"{merged.sensor.min_range:g}–{merged.sensor.max_range:g} m"
        )
    twice = repeated(  # the same transducer of the same log in two inputs
        [(f"{digest} {frame}", str(path)) for path in paths for digest, frame in _logged(path)]
    )
    both: dict[tuple[str, str], str] = {}  # each pair of inputs once, with the first log shared
    for key, first, later in twice:
        both.setdefault((first, later), key)
    warnings += [
        f"{first} and {later} hold samples of one log (sha256 {key[:12]}…): they weigh twice"
        for (first, later), key in both.items()
    ]
    return merged, sources, warnings


def _logged(path: Path) -> list[tuple[str, str]]:
    """(log sha256, transducer frame) of what a samples or statistics file holds, from its meta:
    each log it was extracted from, by each transducer it names ("" for one unnamed sensor)."""
    meta = npz_meta(path)
    logs, table = meta.get("sources"), meta.get("transducers")
    digests = (
        [s.get("sha256") for s in logs if isinstance(s, dict)] if isinstance(logs, list) else []
    )
    frames = (
        [str(t.get("frame")) for t in table if isinstance(t, dict)]
        if isinstance(table, list)
        else []
    )
    return [(d, frame) for d in digests if isinstance(d, str) for frame in frames or [""]]
