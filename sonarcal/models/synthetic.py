"""Synthetic samples drawn from a known inverse sensor model, for tests and benchmarks.

Like ``sklearn.datasets.make_*``: a ground truth to check training against, independent of the
simulator. :class:`ConeArcModel` is a smooth sonar-like ``P(cell occupied | s)``: free space in a
beam in front of the echo, an arc of likely obstacles at the echo range, a background elsewhere.
:func:`synthetic_samples` draws readings, labels the cells along a random straight path from the
sensor (as sense-and-drive would) and draws each label from the model's probability, so
``E[g_bin] = g*`` holds by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid
from ..core.samples import UNKNOWN, Samples, SensorLimits

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ConeArcModel:
    """A known ``P(occupied | s)`` in the sensor grid (metres, radians, probabilities)."""

    beam: float = 0.3
    arc_width: float = 0.12
    arc_growth: float = 0.04
    edge: float = 0.08
    p_background: float = 0.3
    p_free: float = 0.05
    p_peak: float = 0.85

    def probability(
        self, ranges: NDArray[np.floating], grid: Grid, sensor: SensorLimits
    ) -> FloatArray:
        """True probabilities.

        Args:
            ranges: (n,) metres, ``+inf`` no echo, ``-inf`` too close.
            grid: the sensor grid.
            sensor: limits; cells beyond ``max_range`` are not seen by a no-echo reading.

        Returns:
            (n, cells, cells) float64 in [p_free, p_peak].
        """
        s = np.asarray(ranges, dtype=np.float64)[:, None, None]
        centres = grid.cell_centres()
        r = np.hypot(centres[..., 0], centres[..., 1])[None]
        alpha = np.arctan2(centres[..., 1], centres[..., 0])[None]
        in_beam = np.exp(-0.5 * (alpha / self.beam) ** 2)
        finite = np.isfinite(s)
        s_f = np.where(finite, s, 0.0)
        width = self.arc_width + self.arc_growth * s_f
        free = 1.0 / (1.0 + np.exp(-(s_f - 2.0 * width - r) / self.edge))
        arc = np.exp(-0.5 * ((r - s_f) / width) ** 2)
        inner = self.p_free * free + self.p_background * (1.0 - free)
        inner = inner + (self.p_peak - inner) * arc
        no_echo = np.where(r <= sensor.max_range, self.p_free, self.p_background)
        too_close = self.p_background + (self.p_peak - self.p_background) * np.exp(
            -0.5 * (r / max(sensor.min_range, grid.resolution)) ** 2
        )
        inner = np.where(finite, inner, np.where(s > 0, no_echo, too_close))
        return self.p_background + in_beam * (inner - self.p_background)


def path_mask(n: int, grid: Grid, *, rng: np.random.Generator) -> NDArray[np.bool_]:
    """Cells along ``n`` random straight paths from the sensor.

    Each path has a uniform heading and a length uniform up to the grid's half diagonal; a cell is
    on it when its centre lies within half a cell of the segment.

    Returns:
        (n, cells, cells) bool.
    """
    heading = rng.uniform(-np.pi, np.pi, size=n)[:, None, None]
    length = rng.uniform(0.0, grid.half_extent * np.sqrt(2.0), size=n)[:, None, None]
    centres = grid.cell_centres()[None]
    along = centres[..., 0] * np.cos(heading) + centres[..., 1] * np.sin(heading)
    across = -centres[..., 0] * np.sin(heading) + centres[..., 1] * np.cos(heading)
    return (along >= 0.0) & (along <= length) & (np.abs(across) < grid.resolution / 2.0)


def synthetic_samples(
    n: int,
    *,
    rng: np.random.Generator,
    grid: Grid | None = None,
    sensor: SensorLimits | None = None,
    model: ConeArcModel | None = None,
    p_no_echo: float = 0.1,
    p_too_close: float = 0.02,
    range_step: float = 0.001,
) -> Samples:
    """``n`` labelled readings in time order, labels drawn from ``model``.

    Args:
        n: number of samples.
        rng: the only source of randomness.
        grid: sensor grid (default 16 × 16 at 0.25 m).
        sensor: limits (default 0.2–3.0 m, field of view 0.5 rad).
        model: the true inverse sensor model (default :class:`ConeArcModel`).
        p_no_echo: fraction of ``+inf`` readings; ``p_too_close``: fraction of ``-inf``.
        range_step: finite readings are uniform on the limits, rounded to this step (metres).

    Returns:
        Samples with ``stamps = 0.1 · index`` seconds.
    """
    grid = grid or Grid()
    sensor = sensor or SensorLimits(0.2, 3.0, 0.5)
    model = model or ConeArcModel()
    finite = rng.uniform(sensor.min_range, sensor.max_range, size=n)
    finite = np.clip(np.round(finite / range_step) * range_step, sensor.min_range, sensor.max_range)
    kind = rng.random(n)
    ranges = np.where(
        kind < p_no_echo, np.inf, np.where(kind < p_no_echo + p_too_close, -np.inf, finite)
    )
    labels = np.full((n, grid.cells, grid.cells), UNKNOWN, dtype=np.int8)
    chunk = 8192
    for start in range(0, n, chunk):
        part = slice(start, min(n, start + chunk))
        mask = path_mask(part.stop - part.start, grid, rng=rng)
        truth = model.probability(ranges[part], grid, sensor)
        hits = rng.random(truth.shape) < truth
        labels[part] = np.where(mask, hits.astype(np.int8), UNKNOWN)
    stamps = 0.1 * np.arange(n, dtype=np.float64)
    return Samples(ranges.astype(np.float32), labels, stamps, grid, sensor, {"synthetic": True})
