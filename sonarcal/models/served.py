"""Which transducers a model file serves, and the samples it is scored on."""

from __future__ import annotations

import numpy as np

from ..core.samples import Samples
from ..errors import InputError
from .modelfile import TrainedModel

__all__ = ["served_frames", "served_samples"]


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
