"""Which model converts which reading: one model serves every transducer, or each of several
serves the transducers its file names (``train --per-sensor``'s files, one per transducer).

Pure: the models are loaded, the readings' sensor frames come from the log stream.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError, LogError
from ..models.modelfile import TrainedModel
from ..models.served import served_frames

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class ModelSet:
    """The models of one conversion (``convert --model A --model B …``).

    Attributes:
        models: the models; the first gives the grid, limits and fusion policy of the run.
        names: each model's name for messages (its file).
        serves: sensor frame → index of the model that serves it; empty: the one model serves
            every reading.
    """

    models: tuple[TrainedModel, ...]
    names: tuple[str, ...]
    serves: dict[str, int] = field(default_factory=dict)

    @classmethod
    def of(cls, models: Sequence[TrainedModel], names: Sequence[str]) -> ModelSet:
        """Check that several models serve distinct transducers on one grid and sensor.

        Raises:
            InputError: no model, a model of several that names no transducer, a transducer
                served twice, or models of different grids or range limits.
        """
        if not models:
            raise InputError("convert needs a --model")
        if len(models) == 1:
            return cls(tuple(models), tuple(names))
        first = models[0]
        serves: dict[str, int] = {}
        for index, (model, name) in enumerate(zip(models, names, strict=True)):
            frames = served_frames(model)
            if not frames:
                raise InputError(
                    f"{name} names no transducer it serves: a model of every transducer goes "
                    "alone (one --model)"
                )
            if model.grid != first.grid or (model.sensor.min_range, model.sensor.max_range) != (
                first.sensor.min_range,
                first.sensor.max_range,
            ):
                raise InputError(
                    f"{name} has another sensor grid or range limits than {names[0]}: the models "
                    "of one conversion must share them (train them on one samples file)"
                )
            for frame in frames:
                if frame in serves:
                    raise InputError(f"{frame} is served by both {names[serves[frame]]} and {name}")
                serves[frame] = index
        return cls(tuple(models), tuple(names), serves)

    @property
    def first(self) -> TrainedModel:
        return self.models[0]

    def route(self, sensor: IntArray, frames: Sequence[str]) -> IntArray:
        """(n,) the index of the model serving each reading of sensor indices ``sensor`` (n,)
        into ``frames``.

        Raises:
            LogError: a reading of a transducer no model serves.
        """
        if not self.serves:
            return np.zeros(sensor.shape[0], dtype=np.int64)
        table = np.array([self.serves.get(f, -1) for f in frames], dtype=np.int64)
        route = table[sensor]
        if (route < 0).any():
            missing = sorted({frames[i] for i in np.unique(sensor[route < 0]).tolist()})
            raise LogError(
                f"no --model serves transducer {', '.join(missing)} (the models serve "
                f"{', '.join(sorted(self.serves))})"
            )
        return route
