"""Classical (hand-written) inverse sensor models, the map benchmark's baselines (issue 11).

Each is a predictor of the family's one contract, ``predict(ranges) → (n, cells, cells)``
``P(cell occupied | s)`` on the sensor grid, made with a map prior of 0.5: fused, its evidence is
plain ``logit P`` (:attr:`ClassicalModel.prior_free` tells ``convert`` not to subtract a base
rate). A reading of ``+inf`` (no echo) or ``-inf`` (too close) gives 0.5 everywhere, unless a
model says otherwise. Each cell's value is the mean log-odds over ``samples × samples`` points
spread evenly in the cell (``samples = 1``: the cell's centre), so the sensor grid's raster costs
less than a centre lookup.

- :class:`ConeModel` ``cone``: the issue's plain cone. A hard cone of half-angle
  ``field_of_view / 2``; points at range ``ρ < s − w/2`` get log-odds ``logit p_free`` (p 0.3),
  points with ``|ρ − s| ≤ w/2`` get ``logit p_occ`` (p 0.7), ``w`` = ``arc`` × the grid's
  resolution (1), both weighted by ``1 − (β / half-angle)²`` (β the bearing); no update on a
  no-echo reading (or, ``no_echo_free > 0``, free evidence ``no_echo_free · logit p_free`` up to
  ``no_echo_range``). The sum in the map is clamped at ±4.6 by the fusion.
- :class:`RangeSensorLayerModel` ``range-sensor-layer``: ROS ``range_sensor_layer``'s
  ``RangeSensorLayer::sensor_model(r, φ, θ)`` at its defaults, re-implemented from its published
  description: ``λ = δ(φ) γ(θ)`` with ``γ(θ) = 1 − (θ / max_angle)²`` inside ``max_angle =
  field_of_view / 2`` (0 outside) and ``δ(φ) = 1 − (1 + tanh(2 (φ − phi_v))) / 2``, ``phi_v =
  1.2``; with the layer's relative width ``d`` (its code uses the costmap's resolution in metres
  as the fraction: here the grid's, 0.25): ``(1 − λ)/2`` for ``φ < r − 2dr``, rising as
  ``λ/2 ((φ − (r − 2dr)) / dr)² + (1 − λ)/2`` up to ``r − dr``, ``λ (1/2 − J²/2) + 1/2`` with
  ``J = (r − φ) / dr`` up to ``r + dr``, 0.5 beyond. ``clear_on_max_reading = false``: a no-echo
  reading updates nothing; ``inflate_cone = 1`` updates the whole box around the cone (where
  γ = 0 gives 0.5, i.e. nothing). The layer's extra step of writing cost 233 into the echo's
  cell (outside the probabilistic model) is left out.
- ``tuned-cone``: a :class:`ConeModel` with the parameters ``train`` fitted to the sense-and-drive
  labels (:mod:`sonarcal.models.conefit`, the model file's ``meta.tuned_cone``); the map
  benchmark also grid-searches them on calibration drives (``map-tuned-cone``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid

FloatArray = NDArray[np.float64]
CLASSICAL = ("cone", "range-sensor-layer", "tuned-cone")
_CLIP = 1e-6
_CHUNK = 128  # readings evaluated at a time (n × cells² × samples² floats)


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def _points(grid: Grid, samples: int) -> tuple[FloatArray, FloatArray]:
    """Range (c, c, k²) m and bearing (c, c, k²) rad of ``samples²`` points in every cell."""
    offsets = (np.arange(samples) + 0.5) / samples * grid.resolution - 0.5 * grid.resolution
    sub = np.stack(np.meshgrid(offsets, offsets), axis=-1).reshape(-1, 2)
    points = grid.cell_centres()[:, :, None, :] + sub[None, None, :, :]
    return np.hypot(points[..., 0], points[..., 1]), np.arctan2(points[..., 1], points[..., 0])


@dataclass(frozen=True)
class ClassicalModel:
    """Base of the classical models: the grid, the sensor's field of view, the sub-samples."""

    grid: Grid
    field_of_view: float
    samples: int = 4
    _geometry: tuple[FloatArray, FloatArray] = field(init=False, repr=False, compare=False)

    prior_free = True  # made with prior 0.5: fused as plain logit P

    def __post_init__(self) -> None:
        object.__setattr__(self, "_geometry", _points(self.grid, self.samples))

    def logodds(self, ranges: FloatArray) -> FloatArray:
        """(n, c, c, k²) log-odds at the sub-points (subclasses)."""
        raise NotImplementedError

    def predict(self, ranges: NDArray[np.floating]) -> FloatArray:
        """``P(cell occupied | s)`` (n, cells, cells) for readings (n,) metres (±inf allowed)."""
        r = np.asarray(ranges, dtype=np.float64).reshape(-1)
        c = self.grid.cells
        out = np.empty((r.shape[0], c, c))
        for i in range(0, r.shape[0], _CHUNK):
            lo = self.logodds(r[i : i + _CHUNK]).mean(axis=-1)
            out[i : i + _CHUNK] = 1.0 / (1.0 + np.exp(-lo))
        return out

    def to_json(self) -> dict[str, Any]:
        return {"field_of_view": self.field_of_view, "samples": self.samples}


@dataclass(frozen=True)
class ConeModel(ClassicalModel):
    """The plain cone (module docstring); ``half_angle`` None = ``field_of_view / 2``."""

    half_angle: float | None = None
    p_free: float = 0.3
    p_occ: float = 0.7
    arc: float = 1.0
    no_echo_free: float = 0.0
    no_echo_range: float = 2.0

    def logodds(self, ranges: FloatArray) -> FloatArray:
        rho, beta = self._geometry
        half = self.field_of_view / 2.0 if self.half_angle is None else self.half_angle
        weight = np.where(np.abs(beta) <= half, 1.0 - (beta / half) ** 2, 0.0)
        width = self.arc * self.grid.resolution
        finite = np.isfinite(ranges)
        s = np.where(finite, ranges, 0.0)[:, None, None, None]
        free = rho < s - width / 2.0
        hit = np.abs(rho - s) <= width / 2.0
        lo = np.where(free, _logit(self.p_free), np.where(hit, _logit(self.p_occ), 0.0))
        lo = lo * weight * finite[:, None, None, None]
        if self.no_echo_free > 0.0:
            clear = (ranges == math.inf)[:, None, None, None] & (rho < self.no_echo_range)
            lo = lo + clear * (self.no_echo_free * _logit(self.p_free)) * weight
        return lo

    def with_parameters(self, **changes: Any) -> ConeModel:
        return replace(self, **changes)

    def to_json(self) -> dict[str, Any]:
        return {
            **super().to_json(),
            "half_angle": self.field_of_view / 2.0 if self.half_angle is None else self.half_angle,
            "p_free": self.p_free,
            "p_occ": self.p_occ,
            "arc": self.arc,
            "no_echo_free": self.no_echo_free,
            "no_echo_range": self.no_echo_range,
        }


@dataclass(frozen=True)
class RangeSensorLayerModel(ClassicalModel):
    """ROS ``range_sensor_layer``'s model at its defaults (module docstring)."""

    phi_v: float = 1.2
    relative_width: float | None = None  # None: the grid's resolution, as the layer does
    clear_on_max_reading: bool = False

    def logodds(self, ranges: FloatArray) -> FloatArray:
        phi, theta = self._geometry
        max_angle = self.field_of_view / 2.0
        gamma = np.where(np.abs(theta) > max_angle, 0.0, 1.0 - (theta / max_angle) ** 2)
        delta = 1.0 - (1.0 + np.tanh(2.0 * (phi - self.phi_v))) / 2.0
        lam = delta * gamma  # (c, c, k²)
        d = self.grid.resolution if self.relative_width is None else self.relative_width
        finite = np.isfinite(ranges)
        r = np.where(finite, ranges, 0.0)[:, None, None, None]
        dr = np.maximum(d * r, 1e-9)
        rise = lam * 0.5 * ((phi - (r - 2.0 * dr)) / dr) ** 2 + (1.0 - lam) * 0.5
        j = (r - phi) / dr
        peak = lam * ((1.0 - 0.5 * j**2) - 0.5) + 0.5
        p = np.where(
            phi < r - 2.0 * dr,
            (1.0 - lam) * 0.5,
            np.where(phi < r - dr, rise, np.where(phi < r + dr, peak, 0.5)),
        )
        p = np.where(finite[:, None, None, None], p, 0.5)
        if self.clear_on_max_reading:
            p = np.where((ranges == math.inf)[:, None, None, None] & (gamma > 0), 0.0, p)
        p = np.clip(p, _CLIP, 1.0 - _CLIP)
        return np.log(p / (1.0 - p))

    def to_json(self) -> dict[str, Any]:
        return {
            **super().to_json(),
            "phi_v": self.phi_v,
            "relative_width": self.grid.resolution
            if self.relative_width is None
            else self.relative_width,
            "clear_on_max_reading": self.clear_on_max_reading,
        }


def classical_model(
    name: str, grid: Grid, field_of_view: float, *, tuned: dict[str, Any] | None = None
) -> ClassicalModel:
    """The classical model ``name`` (one of :data:`CLASSICAL`) for a sensor grid and the Range's
    ``field_of_view`` (rad); ``tuned``: the tuned cone's parameters (``ConeModel`` fields)."""
    if name == "cone":
        return ConeModel(grid, field_of_view)
    if name == "range-sensor-layer":
        return RangeSensorLayerModel(grid, field_of_view)
    if name == "tuned-cone":
        if tuned is None:
            raise ValueError("the tuned cone needs its parameters (from train or a grid search)")
        return ConeModel(grid, field_of_view, **tuned)
    raise ValueError(f"unknown classical model {name!r}; known: {', '.join(CLASSICAL)}")
