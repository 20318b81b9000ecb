"""What ``sonarcal train`` reports of a model it trained: a frozen :class:`TrainSummary` the CLI
renders and ``train --json`` prints as :meth:`TrainSummary.to_json`, read from the model's meta
(:func:`sonarcal.models.training.train_model`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .evaluation import ModelScores, scores_from_json
from .modelfile import TrainedModel
from .support import FusionPolicy

Part = dict[str, ModelScores] | None
"""One part's scores per model (None: the part held no labelled cell)."""


@dataclass(frozen=True)
class TrainSummary:
    """A trained model: where it went, its samples and labelled cells, the time split (samples per
    part), what training chose, the wall-clock ``seconds``, the fusion policy, how many transducers
    were pooled, the scores on each part and, with ``--per-sensor``, the ``transducer``'s frame."""

    output: str
    n_samples: int
    n_labels: int
    n_train: int
    n_validation: int
    n_test: int
    optimizer: str
    hidden: int
    steps: int
    ridge: float
    validation_loss: float | None
    seconds: float
    fusion: FusionPolicy | None
    transducers: int
    training: Part
    validation: Part
    test: Part
    transducer: str | None = None

    @classmethod
    def of(
        cls, model: TrainedModel, output: Path, seconds: float, transducer: str | None = None
    ) -> TrainSummary:
        """The summary of ``model`` written to ``output`` in ``seconds`` (rounded to ms)."""
        meta = model.meta
        net = meta["network"]
        scores = meta["scores"]
        return cls(
            output=str(output),
            n_samples=meta["n_samples"],
            n_labels=meta["n_labels"],
            n_train=net["n_train"],
            n_validation=net["n_validation"],
            n_test=meta["n_test"],
            optimizer=net["hyper_parameters"]["optimizer"],
            hidden=net["hyper_parameters"]["hidden"],
            steps=net["steps"],
            ridge=net["ridge"],
            validation_loss=net["best_validation_loss"],
            seconds=round(seconds, 3),
            fusion=model.fusion,
            transducers=len(meta.get("transducers", [])),
            training=scores_from_json(scores["training"]),
            validation=scores_from_json(scores["validation"]),
            test=scores_from_json(scores["test"]),
            transducer=transducer,
        )

    def scores(self, part: str) -> Part:
        """The scores on ``part``: ``"training"``, ``"validation"`` or ``"test"``."""
        return {"training": self.training, "validation": self.validation, "test": self.test}[part]

    def to_json(self) -> dict[str, Any]:
        """``train --json``: ``{"transducer" (per sensor only), "output", "n_samples", …,
        "fusion", "transducers", "training", "validation", "test"}``."""
        out: dict[str, Any] = {} if self.transducer is None else {"transducer": self.transducer}
        out |= {
            "output": self.output,
            "n_samples": self.n_samples,
            "n_labels": self.n_labels,
            "n_train": self.n_train,
            "n_validation": self.n_validation,
            "n_test": self.n_test,
            "optimizer": self.optimizer,
            "hidden": self.hidden,
            "steps": self.steps,
            "ridge": self.ridge,
            "validation_loss": self.validation_loss,
            "seconds": self.seconds,
            "fusion": None if self.fusion is None else self.fusion.to_json(),
            "transducers": self.transducers,
        }
        return out | {part: _part_json(self.scores(part)) for part in _PARTS}


_PARTS = ("training", "validation", "test")


def _part_json(scores: Part) -> dict[str, Any] | None:
    return None if scores is None else {name: s.to_json() for name, s in scores.items()}
