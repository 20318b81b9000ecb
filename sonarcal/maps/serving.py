"""Which model converts which reading: one model serves every transducer, or each of several
serves the transducers its file names (``train --per-sensor``'s files, one per transducer).

Pure: the models are loaded, the readings' sensor frames come from the log stream.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..core.samples import Samples
from ..errors import InputError, LogError
from ..models.modelfile import TrainedModel

IntArray = NDArray[np.int64]


def served_frames(model: TrainedModel) -> list[str]:
    """The sensor frames of the transducers ``model`` was trained on ([] if its file does not
    say: a file from before sonarcal recorded them)."""
    return [str(t["frame"]) for t in model.meta.get("transducers", [])]


def served_samples(samples: Samples, model: TrainedModel, name: str) -> tuple[Samples, list[str]]:
    """The samples a one-transducer model (``train --per-sensor``'s) is scored on: its own
    transducer's, with a note saying so; all of them, and no note, otherwise (a pooled model
    serves every transducer, as ``convert`` uses it). ``name``: the model's, for messages.

    Raises:
        InputError: none of the samples is of the model's transducer.
    """
    frames = served_frames(model)
    if len(frames) != 1 or samples.transducer is None:
        return samples, []
    own = [i for i, t in enumerate(samples.transducers) if t.frame == frames[0]]
    if len(own) == len(samples.transducers):
        return samples, []
    named = ", ".join(t.frame for t in samples.transducers)
    if not own:
        raise InputError(
            f"{name} serves {frames[0]}; the samples are of {named}: give the model of those "
            "transducers"
        )
    kept = samples.select(np.isin(samples.transducer, own))
    note = (
        f"{name} serves {frames[0]}: scored on the {len(kept):,} of the {len(samples):,} samples "
        f"that are its transducer's (the file holds {named})"
    )
    return kept, [note]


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
