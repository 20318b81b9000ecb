"""The network's input axis and the per-range sufficient statistics every model trains on.

**Input axis.** The network has one input, a position ``x`` in metres. With ``H`` hidden units and
sensor limits ``[min_range, max_range]`` the centre spacing is ``d = (max_range − min_range) / (H −
3)`` and the ``H`` centres sit at ``min_range − d, min_range, …, max_range, max_range + d``: ``H −
2`` centres cover the finite readings and one centre each sits at the place of ``-inf`` (too close,
``x = min_range − d``) and ``+inf`` (no echo, ``x = max_range + d``). A finite reading outside the
limits (extract drops those) is clipped onto ``[min_range, max_range]``; NaN is refused.

**Sufficient statistics.** Every model here depends on a sample only through its reading, so the
masked squared error of a training set is exact from, per distinct input position ``u`` and cell
``i``: the number of labelled cells ``N_ui``, the sum of their targets ``K_ui`` (the hit count for
binary labels) and the sum of squared targets ``Q_ui``:
``Σ_n m_ni (t_ni − o_i(x_n))² = Σ_u Σ_i (Q_ui − 2 o_ui K_ui + o_ui² N_ui)``.
Positions are grouped exactly when there are at most as many distinct values as the quantisation
lattice has points (``32 (H − 1) + 1``, 609 for 20 units: the usual case for a sensor that reports
whole centimetres); otherwise each position is rounded to the lattice of step ``d / 32``. That
moves an input by at most ``d / 64`` (2.6 mm for the default 20 units over 0.2–3 m), 1/32 of the
initial width ``d / 2``; ``RangeStats.max_shift`` records the largest shift applied. Rounding acts
like zero-mean input noise of standard deviation ``d / (32 √12)``: on 100k synthetic samples the
best validation loss with step ``d / 32`` equals that with ``d / 64`` to six digits.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.trainstats import LabelTable
from ..errors import InputError

FloatArray = NDArray[np.float64]

BINS_PER_SPACING = 32
_CHUNK_ROWS = 16384


@dataclass(frozen=True)
class InputAxis:
    """Where readings sit on the network's input axis (metres) and how they are quantised."""

    min_range: float
    max_range: float
    hidden: int = 20

    def __post_init__(self) -> None:
        if not (isinstance(self.hidden, int) and self.hidden >= 4):
            raise InputError(f"the network needs at least 4 hidden units, got {self.hidden!r}")
        lo, hi = float(self.min_range), float(self.max_range)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo < hi):
            raise InputError(
                f"sensor limits must satisfy 0 <= min_range < max_range, got [{lo}, {hi}] m; "
                "check the Range messages' min_range/max_range"
            )

    @property
    def spacing(self) -> float:
        """Distance between adjacent centres, metres."""
        return (self.max_range - self.min_range) / (self.hidden - 3)

    @property
    def low(self) -> float:
        """Position of ``-inf`` (too close) and of the first centre, metres."""
        return self.min_range - self.spacing

    @property
    def high(self) -> float:
        """Position of ``+inf`` (no echo) and of the last centre, metres."""
        return self.max_range + self.spacing

    @property
    def step(self) -> float:
        """Quantisation step of the statistics lattice, metres."""
        return self.spacing / BINS_PER_SPACING

    @property
    def lattice_points(self) -> int:
        """Number of lattice points from ``low`` to ``high``."""
        return BINS_PER_SPACING * (self.hidden - 1) + 1

    def centres(self) -> FloatArray:
        """(hidden,) evenly spaced centres from ``low`` to ``high``, metres."""
        return self.low + np.arange(self.hidden, dtype=np.float64) * self.spacing

    def positions(self, ranges: NDArray[np.floating]) -> FloatArray:
        """Input positions of readings.

        Args:
            ranges: (n,) metres; ``+inf`` no echo, ``-inf`` too close.

        Returns:
            (n,) float64 metres: finite readings clipped onto ``[min_range, max_range]``, ``-inf``
            at :attr:`low`, ``+inf`` at :attr:`high`.
        """
        s = np.asarray(ranges, dtype=np.float64)
        if s.ndim != 1:
            raise InputError(f"ranges must be a 1-D array, got shape {s.shape}")
        if np.isnan(s).any():
            raise InputError(
                "ranges hold NaN; NaN readings are invalid (REP 117) and must be dropped"
            )
        x = np.clip(s, self.min_range, self.max_range)
        x[s == np.inf] = self.high
        x[s == -np.inf] = self.low
        return x

    def ranges_of(self, positions: FloatArray) -> FloatArray:
        """Inverse of :meth:`positions` on its image: (n,) metres with ``±inf`` restored."""
        s = np.array(positions, dtype=np.float64)
        s[positions >= self.high] = np.inf
        s[positions <= self.low] = -np.inf
        return s

    def to_json(self) -> dict[str, float | int]:
        return {
            "min_range": self.min_range,
            "max_range": self.max_range,
            "hidden": self.hidden,
            "spacing": self.spacing,
            "neg_inf_position": self.low,
            "pos_inf_position": self.high,
            "quantisation_step": self.step,
        }


@dataclass(frozen=True)
class RangeStats:
    """Per distinct input position and cell: labelled count, target sum, squared-target sum.

    Attributes:
        axis: the input axis the positions are on.
        positions: (U,) ascending distinct input positions, metres.
        samples: (U,) number of samples at each position.
        counts: (U, C) labelled cells per position and cell (C = cells², row-major).
        sums: (U, C) sum of targets over labelled cells (hit count for binary labels).
        squares: (U, C) sum of squared targets over labelled cells.
        max_shift: largest distance a sample's position was moved by quantisation, metres.
    """

    axis: InputAxis
    positions: FloatArray
    samples: NDArray[np.int64]
    counts: FloatArray
    sums: FloatArray
    squares: FloatArray
    max_shift: float

    @property
    def n_labels(self) -> int:
        """Total number of labelled cells."""
        return round(float(self.counts.sum()))

    def sse(self, outputs: FloatArray) -> float:
        """Masked summed squared error of outputs (U, C) against the targets."""
        return float(
            self.squares.sum()
            - 2.0 * np.einsum("uc,uc->", outputs, self.sums)
            + np.einsum("uc,uc,uc->", outputs, outputs, self.counts)
        )

    def coarsened(self, step: float) -> RangeStats:
        """The same statistics merged onto a coarser lattice of ``step`` metres.

        ``±inf`` keep their own groups; a merged group sits at the sample-weighted mean position
        of what it merges.
        """
        finite = (self.positions > self.axis.low) & (self.positions < self.axis.high)
        keys = np.where(
            finite,
            np.round((self.positions - self.axis.min_range) / step).astype(np.int64) + 1,
            np.where(self.positions <= self.axis.low, 0, np.iinfo(np.int64).max),
        )
        unique, inverse = np.unique(keys, return_inverse=True)
        n_groups = unique.shape[0]
        samples = np.bincount(inverse, weights=self.samples, minlength=n_groups)
        weighted = np.bincount(inverse, weights=self.samples * self.positions, minlength=n_groups)
        positions = weighted / np.maximum(samples, 1)

        def merge(table: FloatArray) -> FloatArray:
            out = np.zeros((n_groups, table.shape[1]))
            np.add.at(out, inverse, table)
            return out

        return RangeStats(
            self.axis,
            positions,
            samples.astype(np.int64),
            merge(self.counts),
            merge(self.sums),
            merge(self.squares),
            max(self.max_shift, step / 2.0),
        )


def _group(axis: InputAxis, positions: FloatArray) -> tuple[FloatArray, NDArray[np.intp], float]:
    """Distinct (or quantised) positions, each sample's group, and the largest shift applied."""
    exact, inverse = np.unique(positions, return_inverse=True)
    if exact.shape[0] <= axis.lattice_points:
        return exact, inverse, 0.0
    keys = np.round((positions - axis.low) / axis.step)
    quantised = axis.low + keys * axis.step
    unique, inverse = np.unique(quantised, return_inverse=True)
    return unique, inverse, float(np.max(np.abs(quantised - positions)))


def stats_from_labels(
    axis: InputAxis, ranges: NDArray[np.floating], labels: NDArray[np.int8]
) -> RangeStats:
    """Statistics of binary labels.

    Args:
        axis: the input axis.
        ranges: (n,) metres.
        labels: (n, cells, cells) int8, -1 unknown, 0 free, 1 hit.
    """
    flat = labels.reshape(labels.shape[0], -1)

    def rows_fn(rows: slice) -> tuple[NDArray[np.bool_], NDArray[np.generic]]:
        block = flat[rows]
        return block >= 0, block

    return _accumulate(axis, ranges, flat.shape[1], rows_fn)


def stats_from_table(axis: InputAxis, table: LabelTable) -> RangeStats:
    """The statistics of a :class:`~sonarcal.core.trainstats.LabelTable`'s binary labels: the
    same as :func:`stats_from_labels` on the samples it sums (the counts are integers)."""
    unique, inverse, shift = _group(axis, axis.positions(table.ranges))
    n_groups, n_cells = unique.shape[0], table.grid.cells**2

    def merge(values: FloatArray) -> FloatArray:
        out = np.zeros((n_groups, n_cells))
        np.add.at(out, inverse, values.reshape(-1, n_cells))
        return out

    hits = merge(table.hits)
    return RangeStats(
        axis,
        unique,
        np.bincount(inverse, weights=table.samples, minlength=n_groups).astype(np.int64),
        merge(table.labelled),
        hits,
        hits,
        shift,
    )


def stats_from_targets(
    axis: InputAxis,
    ranges: NDArray[np.floating],
    targets: NDArray[np.floating],
    mask: NDArray[np.bool_],
) -> RangeStats:
    """Statistics of real-valued targets.

    Args:
        axis: the input axis.
        ranges: (n,) metres.
        targets: (n, cells, cells) targets in [0, 1].
        mask: (n, cells, cells) True where a target is known.
    """
    if targets.shape != mask.shape or targets.shape[0] != np.shape(ranges)[0]:
        raise InputError(
            f"targets {targets.shape}, mask {mask.shape} and ranges {np.shape(ranges)} disagree"
        )
    t = targets.reshape(targets.shape[0], -1)
    m = mask.reshape(mask.shape[0], -1)

    def rows_fn(rows: slice) -> tuple[NDArray[np.bool_], NDArray[np.generic]]:
        return m[rows], t[rows]

    return _accumulate(axis, ranges, t.shape[1], rows_fn)


# rows -> (mask, values): values are labels (0/1 where labelled) or real targets
RowsFn = Callable[[slice], tuple[NDArray[np.bool_], NDArray[np.generic]]]


def _accumulate(
    axis: InputAxis, ranges: NDArray[np.floating], n_cells: int, rows_fn: RowsFn
) -> RangeStats:
    """Sum masks and targets per group in row chunks (memory stays O(chunk · cells))."""
    positions = axis.positions(np.asarray(ranges))
    unique, inverse, shift = _group(axis, positions)
    n_groups = unique.shape[0]
    size = n_groups * n_cells
    counts = np.zeros(size)
    sums = np.zeros(size)
    squares = np.zeros(size)
    for start in range(0, positions.shape[0], _CHUNK_ROWS):
        rows = slice(start, start + _CHUNK_ROWS)
        mask, values = rows_fn(rows)
        flat = np.flatnonzero(mask)  # 2-D np.nonzero is several times slower
        row, cell = np.divmod(flat, n_cells)
        key = inverse[rows][row] * n_cells + cell
        picked = values.reshape(-1)[flat].astype(np.float64)
        counts += np.bincount(key, minlength=size)
        sums += np.bincount(key, weights=picked, minlength=size)
        squares += np.bincount(key, weights=picked * picked, minlength=size)
    return RangeStats(
        axis,
        unique,
        np.bincount(inverse, minlength=n_groups).astype(np.int64),
        counts.reshape(n_groups, n_cells),
        sums.reshape(n_groups, n_cells),
        squares.reshape(n_groups, n_cells),
        shift,
    )
