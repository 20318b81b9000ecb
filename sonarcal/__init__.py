"""sonarcal: learn a range sensor's inverse sensor model P(cell occupied | reading) from logs.

After van Dam, Kröse and Groen, "Neural Network Applications in Sensor Fusion for an Autonomous
Mobile Robot". The commands (``sonarcal --help``) are thin layers over the functions exported here.

The exports load when first used, so that importing :mod:`sonarcal.cli` sets the command line's
BLAS threads before numpy loads (see there).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ._version import __version__
from .errors import ConfigError, InputError, LogError, OutputError, SonarcalError

if TYPE_CHECKING:
    from .core.grid import Grid
    from .core.samples import Samples, load_samples, save_samples
    from .models.modelfile import TrainedModel, load_model

_HOMES = {
    "Grid": ".core.grid",
    "Samples": ".core.samples",
    "load_samples": ".core.samples",
    "save_samples": ".core.samples",
    "TrainedModel": ".models.modelfile",
    "load_model": ".models.modelfile",
}

__all__ = [
    "ConfigError",
    "Grid",
    "InputError",
    "LogError",
    "OutputError",
    "Samples",
    "SonarcalError",
    "TrainedModel",
    "__version__",
    "load_model",
    "load_samples",
    "save_samples",
]


def __getattr__(name: str) -> Any:
    """An export, imported on first use and kept; or a subpackage (``sonarcal.models``)."""
    if name in _HOMES:
        value = getattr(importlib.import_module(_HOMES[name], __name__), name)
    else:
        try:
            value = importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as err:
            if err.name != f"{__name__}.{name}":
                raise
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
