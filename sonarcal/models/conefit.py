"""The cone's parameters fitted to sense-and-drive labels: the ``tuned-cone`` that ``train`` stores.

Pure numpy. The classical cone (:class:`sonarcal.maps.classical.ConeModel`) has five numbers a user
otherwise guesses: half-angle, ``p_free``, ``p_occ``, arc width, and what a no-echo reading clears.
This fits them to the labels the learned network is trained on, so that a user who would rather
fuse a cone gets one calibrated on their own sensor (issue 11's fallback; docs/maps.md measures it):

- ``half_angle``: half the Range's ``field_of_view`` (the labels do not separate the beam from the
  walls that extend sideways beyond it: hits at the echo's range stay frequent out to ±25° on the
  simulator's 30° sonar), the arc one cell (``arc = 1``);
- with cell centres at range ``ρ`` and bearing ``β`` from the sensor, over the cells with
  ``|β| ≤ half_angle`` and ``ρ ≤ max_range`` (:func:`~sonarcal.models.fieldofview.in_beam_cells`):
  ``f_free`` the hit frequency of labelled cells with ``ρ < s − res/2``,
  ``f_occ`` of those with ``|ρ − s| ≤ res/2`` (finite readings), ``f_none`` of all cells of
  no-echo readings; ``π`` the hit frequency of every labelled cell; each smoothed
  ``(k + ½) / (n + 1)``;
- the cone's log-odds are the labels' evidence against ``π``, tempered by :data:`TEMPER`
  (readings of one wall are not independent; a cone is fused without novelty weights):
  ``logit p_free = t (logit f_free − logit π)``, ``logit p_occ = t (logit f_occ − logit π)``;
- ``no_echo_free``: the no-echo evidence as a fraction of the free evidence, ``(logit f_none −
  logit π) / (logit f_free − logit π)`` clipped to [0, 1], up to ``no_echo_range = max_range``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.samples import Samples
from ..core.trainstats import LabelTable

TEMPER = 0.1
"""The factor on the labels' evidence (the best of 0.5, 0.3, 0.2, 0.1 on the map benchmark's
calibration mapping drives; docs/maps.md)."""

BoolArray = NDArray[np.bool_]


def _frequency(table: LabelTable, region: BoolArray) -> tuple[float, int]:
    """Smoothed hit frequency ``(k + ½) / (n + 1)`` of the labels in ``region`` (U, c, c) and
    their count ``n``."""
    n = round(float(table.labelled[region].sum()))
    return (float(table.hits[region].sum()) + 0.5) / (n + 1.0), n


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def fit_cone(samples: Samples | LabelTable, *, temper: float = TEMPER) -> dict[str, Any]:
    """The cone's parameters (``ConeModel`` fields, radians) and the frequencies they came from.

    Returns:
        ``{"half_angle", "p_free", "p_occ", "arc", "no_echo_free", "no_echo_range",
        "fit": {"temper", "base_rate", "free", "occupied", "no_echo", "labels": {…}}}``.
    """
    table = samples if isinstance(samples, LabelTable) else LabelTable.from_samples(samples)
    grid, sensor = table.grid, table.sensor
    centres = grid.cell_centres()
    rho = np.hypot(centres[..., 0], centres[..., 1])
    half_angle = sensor.cone_width() / 2.0
    inside = np.abs(np.arctan2(centres[..., 1], centres[..., 0])) <= half_angle
    ranges = table.ranges
    finite = np.isfinite(ranges)
    depth = rho[None] - np.where(finite, ranges, 0.0)[:, None, None]  # (U, c, c) m past the echo
    cone = inside[None] & finite[:, None, None]
    base, _ = _frequency(table, np.ones(depth.shape, bool))
    free, n_free = _frequency(table, cone & (depth < -grid.resolution / 2.0))
    occupied, n_occupied = _frequency(table, cone & (np.abs(depth) <= grid.resolution / 2.0))
    none, n_none = _frequency(table, inside[None] & np.isposinf(ranges)[:, None, None])
    free_evidence = _logit(free) - _logit(base)
    no_echo = (_logit(none) - _logit(base)) / free_evidence if n_none and free_evidence < 0 else 0.0
    return {
        "half_angle": half_angle,
        "p_free": _sigmoid(temper * free_evidence),
        "p_occ": _sigmoid(temper * (_logit(occupied) - _logit(base))),
        "arc": 1.0,
        "no_echo_free": float(np.clip(no_echo, 0.0, 1.0)),
        "no_echo_range": float(sensor.max_range),
        "fit": {
            "temper": temper,
            "base_rate": base,
            "free": free,
            "occupied": occupied,
            "no_echo": none,
            "labels": {"free": n_free, "occupied": n_occupied, "no_echo": n_none},
        },
    }
