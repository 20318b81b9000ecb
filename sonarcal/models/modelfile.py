"""The model file of SPEC §3: the network and baselines as arrays, everything else in ``meta``.

Arrays (float64): ``network_centres`` (H,) m, ``network_widths`` (H,) m, ``network_weights``
(H, cells, cells); ``gaussian_parameters`` (6,) in
:class:`~sonarcal.models.baselines.GaussianParameters` order; ``histogram_edges`` (B + 1,) m and
``histogram_probabilities`` (B + 2, cells, cells) (the finite bins, then ``-inf``, then ``+inf``);
``fusion_mask`` (cells, cells) int8, the :class:`~sonarcal.models.support.FusionPolicy`'s mask
(its other fields in ``meta.fusion``; a file without them is fused everywhere, as before).
``meta`` (JSON): ``kind = "model"``, ``format_version``, ``sonarcal_version``, ``grid``, ``sensor``,
``input_axis``, ``network`` (hyper-parameters and what training chose), ``training_curve``,
``scores``, ``baselines``, ``fusion``, ``tuned_cone`` (:mod:`sonarcal.models.conefit`), ``seed``,
``samples_sha256`` and counts. Loading never unpickles.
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
from .baselines import GaussianModel, HistogramModel, PriorModel
from .network import RBFNetwork
from .rangestats import InputAxis
from .support import FusionPolicy

FloatArray = NDArray[np.float64]

FORMAT_VERSION = 1
KIND = "model"
BASELINES = ("gaussian", "histogram", "prior")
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
        baselines: ``{"gaussian": …, "histogram": …, "prior": …}`` fitted baselines.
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
    """The arrays a model file holds."""
    net = model.network
    gaussian = model.baselines["gaussian"]
    histogram = model.baselines["histogram"]
    assert isinstance(gaussian, GaussianModel)
    assert isinstance(histogram, HistogramModel)
    fusion = {} if model.fusion is None else {"fusion_mask": model.fusion.mask.astype(np.int8)}
    return {
        **fusion,
        "network_centres": net.centres_.astype(np.float64),
        "network_widths": net.widths_.astype(np.float64),
        "network_weights": net.weights_.astype(np.float64),
        "gaussian_parameters": gaussian.parameter_array(),
        "histogram_edges": histogram.edges_.astype(np.float64),
        "histogram_probabilities": histogram.probabilities_.astype(np.float64),
    }


def save_model(path: Path, model: TrainedModel, *, force: bool) -> None:
    """Write ``model`` to ``path`` atomically; the same model gives the same bytes."""
    meta = {
        **model.meta,
        "kind": KIND,
        "format_version": FORMAT_VERSION,
        "sonarcal_version": __version__,
        "grid": model.grid.to_json(),
        "sensor": model.sensor.to_json(),
        "input_axis": model.network.axis_.to_json(),
    }
    if model.fusion is not None:
        meta["fusion"] = model.fusion.to_json()
    write_npz(Path(path), model_arrays(model), _json_safe(meta), force=force)


def load_model(path: Path | str) -> TrainedModel:
    """Read a model file written by ``sonarcal train``.

    Raises:
        InputError: not a sonarcal model file, a newer format version, missing or malformed
            arrays or meta, an object array.
    """
    path = Path(path)
    arrays, meta = read_npz(path, kind=KIND, max_version=FORMAT_VERSION)
    for name in _ARRAYS:
        if name not in arrays or arrays[name].dtype.kind != "f":
            raise InputError(f"{path}: model file lacks a valid '{name}' array; retrain the model")
    a = {name: arrays[name].astype(np.float64) for name in _ARRAYS}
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
        gaussian = GaussianModel.from_parameters(
            GaussianModel.parameters_from_array(a["gaussian_parameters"]), grid, sensor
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
