"""The model file of SPEC §3: the network and baselines as arrays, everything else in ``meta``.

Arrays (float64): ``network_centres`` (H,) m, ``network_widths`` (H,) m, ``network_weights``
(H, cells, cells); ``gaussian_parameters`` (6,) in
:class:`~sonarcal.models.baselines.GaussianParameters` order; ``histogram_edges`` (B + 1,) m and
``histogram_probabilities`` (B + 2, cells, cells) (the finite bins, then ``-inf``, then ``+inf``);
``base_rate_probabilities`` (cells, cells), the base-rate model and the Gaussian's prior;
``fusion_mask`` (cells, cells) int8, the :class:`~sonarcal.models.support.FusionPolicy`'s mask
(its other fields in ``meta.fusion``; a file without them is fused everywhere, as before).
``meta`` (JSON): ``kind = "model"``, ``format_version``, ``sonarcal_version``, ``grid``, ``sensor``,
``input_axis``, ``network`` (hyper-parameters and what training chose), ``training_curve``,
``scores``, ``baselines``, ``fusion``, ``tuned_cone`` (:mod:`sonarcal.models.conefit`), ``seed``,
``samples_sha256`` and counts. Loading never unpickles.

Format 1 (before the base rate) still loads: without ``base_rate_probabilities`` there is no
``base_rate`` model and the Gaussian keeps the prior 0.5 it was fitted with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from .._version import __version__
from ..core.grid import Grid
from ..core.npzfile import read_npz, write_npz
from ..core.samples import SensorLimits
from ..errors import InputError
from .baselines import PRIOR, BaseRateModel, GaussianModel, HistogramModel, PriorModel
from .network import RBFNetwork
from .rangestats import InputAxis
from .support import FusionPolicy

FloatArray = NDArray[np.float64]

FORMAT_VERSION = 2
KIND = "model"
BASELINES = ("gaussian", "histogram", "base_rate", "prior")
_BASE_RATE = "base_rate_probabilities"  # from format 2 on
_ARRAYS = (
    "network_centres",
    "network_widths",
    "network_weights",
    "gaussian_parameters",
    "histogram_edges",
    "histogram_probabilities",
)


class Predictor(Protocol):
    """Anything that maps readings to occupancy probabilities."""

    def predict(self, ranges: NDArray[np.floating]) -> FloatArray: ...


@dataclass(frozen=True)
class TrainedModel:
    """A trained network with its baselines, as ``sonarcal.load_model`` returns it.

    Attributes:
        grid: the sensor grid (cells, resolution).
        sensor: the sensor limits it was trained for.
        network: the fitted :class:`~sonarcal.models.network.RBFNetwork`.
        baselines: ``{"gaussian": …, "histogram": …, "base_rate": …, "prior": …}`` fitted
            baselines (no ``base_rate`` in a format-1 file).
        meta: what the model file's ``meta`` holds (hyper-parameters, curve, scores, …).
        fusion: how its sensor grids enter a map; None (files of sonarcal before the mask):
            every cell, at full weight.
    """

    grid: Grid
    sensor: SensorLimits
    network: RBFNetwork
    baselines: dict[str, Predictor]
    meta: dict[str, Any] = field(default_factory=dict)
    fusion: FusionPolicy | None = None

    def predict(self, ranges: NDArray[np.floating]) -> FloatArray:
        """The network's ``P(cell occupied | s)``: (n, cells, cells) float64 for ranges (n,) m."""
        return self.network.predict(ranges)

    def models(self) -> dict[str, Predictor]:
        """Every model by name: ``network`` then the baselines."""
        return {"network": self.network, **self.baselines}


def _json_safe(value: Any) -> Any:
    """Non-finite floats become None (the file's JSON is strict)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def model_arrays(model: TrainedModel) -> dict[str, np.ndarray]:
    """The arrays a model file holds (no base rate: those of format 1)."""
    net = model.network
    gaussian = model.baselines["gaussian"]
    histogram = model.baselines["histogram"]
    assert isinstance(gaussian, GaussianModel)
    assert isinstance(histogram, HistogramModel)
    arrays = {
        "network_centres": net.centres_.astype(np.float64),
        "network_widths": net.widths_.astype(np.float64),
        "network_weights": net.weights_.astype(np.float64),
        "gaussian_parameters": gaussian.parameter_array(),
        "histogram_edges": histogram.edges_.astype(np.float64),
        "histogram_probabilities": histogram.probabilities_.astype(np.float64),
    }
    if model.fusion is not None:
        arrays["fusion_mask"] = model.fusion.mask.astype(np.int8)
    base_rate = model.baselines.get("base_rate")
    if base_rate is None:
        if np.any(gaussian.prior_ != PRIOR):
            raise InputError("a model whose gaussian has a base-rate prior needs its base_rate")
        return arrays
    assert isinstance(base_rate, BaseRateModel)
    if not np.array_equal(gaussian.prior_, base_rate.probabilities_):
        raise InputError("the gaussian's prior must be the model's base rate to be saved")
    return {**arrays, _BASE_RATE: base_rate.probabilities_.astype(np.float64)}


def save_model(path: Path, model: TrainedModel, *, force: bool) -> None:
    """Write ``model`` to ``path`` atomically; the same model gives the same bytes.

    A model without a ``base_rate`` (one loaded from a format-1 file) is written as format 1.
    """
    arrays = model_arrays(model)
    meta = {
        **model.meta,
        "kind": KIND,
        "format_version": FORMAT_VERSION if _BASE_RATE in arrays else 1,
        "sonarcal_version": __version__,
        "grid": model.grid.to_json(),
        "sensor": model.sensor.to_json(),
        "input_axis": model.network.axis_.to_json(),
    }
    if model.fusion is not None:
        meta["fusion"] = model.fusion.to_json()
    write_npz(Path(path), arrays, _json_safe(meta), force=force)


def load_model(path: Path | str) -> TrainedModel:
    """Read a model file written by ``sonarcal train``.

    A format-1 file has no ``base_rate`` baseline and its Gaussian keeps the prior 0.5.

    Raises:
        InputError: not a sonarcal model file, a newer format version, missing or malformed
            arrays or meta, an object array.
    """
    path = Path(path)
    arrays, meta = read_npz(path, kind=KIND, max_version=FORMAT_VERSION)
    names = _ARRAYS if meta["format_version"] < 2 else (*_ARRAYS, _BASE_RATE)
    for name in names:
        if name not in arrays or arrays[name].dtype.kind != "f":
            raise InputError(f"{path}: model file lacks a valid '{name}' array; retrain the model")
    a = {name: arrays[name].astype(np.float64) for name in names}
    try:
        grid = Grid.from_json(meta.get("grid"))
        sensor = SensorLimits.from_json(meta.get("sensor"))
        hyper = dict(meta["network"]["hyper_parameters"])
        axis = InputAxis(sensor.min_range, sensor.max_range, int(hyper["hidden"]))
        network = RBFNetwork.from_parameters(
            axis, grid, a["network_centres"], a["network_widths"], a["network_weights"], **hyper
        )
        ridge = meta["network"].get("ridge")
        network.ridge_ = float(ridge) if ridge is not None else 0.0
        base_rate = BaseRateModel.from_parameters(a[_BASE_RATE], grid) if _BASE_RATE in a else None
        gaussian = GaussianModel.from_parameters(
            GaussianModel.parameters_from_array(a["gaussian_parameters"]),
            grid,
            sensor,
            None if base_rate is None else base_rate.probabilities_,
        )
        histogram = HistogramModel.from_parameters(
            a["histogram_edges"], a["histogram_probabilities"], grid, sensor
        )
        fusion = _fusion(arrays, meta, grid)
    except InputError as err:
        raise InputError(f"{path}: {err}") from err
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise InputError(f"{path}: model meta is malformed ({err!r}); retrain the model") from err
    baselines: dict[str, Predictor] = {
        "gaussian": gaussian,
        "histogram": histogram,
        **({} if base_rate is None else {"base_rate": base_rate}),
        "prior": PriorModel.for_grid(grid),
    }
    return TrainedModel(grid, sensor, network, baselines, meta, fusion)


def _fusion(arrays: dict[str, np.ndarray], meta: dict[str, Any], grid: Grid) -> FusionPolicy | None:
    """The file's fusion policy, or None when it has none (an older file)."""
    if "fusion_mask" not in arrays:
        return None
    mask = arrays["fusion_mask"]
    if mask.shape != (grid.cells, grid.cells) or mask.dtype.kind not in "iub":
        raise ValueError(f"fusion_mask has shape {mask.shape}, dtype {mask.dtype}")
    settings = meta["fusion"]
    return FusionPolicy(
        mask != 0,
        temper=float(settings["temper"]),
        no_echo=bool(settings["no_echo"]),
        bin_width=float(settings["bin_width"]),
        novelty_window=int(settings.get("novelty_window", 0)),
    )
