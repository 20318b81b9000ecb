"""sonarcal: learn a range sensor's inverse sensor model P(cell occupied | reading) from logs.

After van Dam, Kröse and Groen, "Neural Network Applications in Sensor Fusion for an Autonomous
Mobile Robot". The commands (``sonarcal --help``) are thin layers over the functions exported here.
"""

from ._version import __version__
from .core.grid import Grid
from .core.samples import Samples, load_samples, save_samples
from .errors import ConfigError, InputError, LogError, OutputError, SonarcalError
from .models.modelfile import TrainedModel, load_model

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
