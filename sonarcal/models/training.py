"""Training as ``sonarcal train`` runs it.

:func:`train_model` splits the samples by time into training, validation and test parts (the last
``test_fraction`` is the test part, the last ``validation_fraction`` of the rest the validation
part), fits the network and every baseline on the same training part (the network tunes its ridge
and stops early on the validation part) and scores them on all three
(:mod:`sonarcal.models.evaluation`): only the test part is held out from everything.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Protocol, TypeVar

import numpy as np

from ..core.grid import Grid
from ..core.progress import ProgressFn, no_progress
from ..core.samples import Samples, SensorLimits, Transducer
from ..core.trainstats import LabelTable, TrainingStats, split_blocks
from ..errors import InputError
from .baselines import BaseRateModel, GaussianModel, HistogramModel, PriorModel
from .conefit import fit_cone
from .evaluation import Evaluation, check_labels, evaluate_model, evaluate_table
from .modelfile import Predictor, TrainedModel
from .network import Optimizer, RBFNetwork, time_split
from .rangestats import InputAxis, RangeStats, stats_from_labels, stats_from_table
from .rbf import DEFAULT_LEARNING_RATE
from .support import FusionPolicy


def train_model(
    samples: Samples,
    *,
    hidden: int = 20,
    optimizer: Optimizer = "fast",
    seed: int = 0,
    learn_centres: bool = False,
    epochs: int | None = None,
    learning_rate: float | None = None,
    validation_fraction: float = 0.2,
    test_fraction: float = 0.2,
    samples_sha256: str | None = None,
    progress: ProgressFn = no_progress,
) -> TrainedModel:
    """Fit the network and the baselines on the training part and score them on every part.

    Args:
        samples: labelled readings (any order; split by stamps).
        hidden, optimizer, seed, learn_centres, epochs, learning_rate, validation_fraction:
            the network's hyper-parameters (see :class:`~sonarcal.models.network.RBFNetwork`);
            ``validation_fraction`` is of the samples before the test part.
        test_fraction: the last fraction of the samples by time, held out from every fit and
            choice; 0 scores on no test part.
        samples_sha256: the samples file's digest, recorded in the model's meta.
        progress: called as training proceeds, with the current validation loss.

    Raises:
        InputError: no labelled cells, or invalid hyper-parameters.
    """
    check_labels(samples, "the samples")
    _check_test_fraction(test_fraction)
    fitted, test = time_split(samples, test_fraction)
    check_labels(fitted, "the samples before the test part")
    network = _network(
        hidden,
        optimizer=optimizer,
        seed=seed,
        learn_centres=learn_centres,
        epochs=epochs,
        learning_rate=learning_rate,
        validation_fraction=validation_fraction,
    )
    train, val = time_split(fitted, validation_fraction)
    axis = network.input_axis(samples.sensor)
    network, fit = _concurrently(
        lambda: network.fit(fitted, progress=progress),
        lambda: _fit_beside_samples(axis, samples, train=train, fitted=fitted),
    )
    meta = _data_meta(
        seed=seed,
        source={"samples_sha256": samples_sha256},
        n_samples=len(samples),
        transducers=samples.transducers,
        n_labels=samples.n_labels,
        test_fraction=test_fraction,
        n_test=len(test),
    )
    parts = {"training": train, "validation": val, "test": test}
    return _scored(network, fit, parts, evaluate_model, meta=meta)


def _inputs_sha256(inputs: list[dict[str, str]]) -> str | None:
    """The training data's digest: the one input file's sha256, or for several that of their
    digests joined in order (one line each); None without inputs."""
    if len(inputs) == 1:
        return inputs[0].get("sha256")
    if not inputs:
        return None
    joined = "".join(f"{i.get('sha256')}\n" for i in inputs)
    return hashlib.sha256(joined.encode()).hexdigest()


def train_model_stats(
    stats: TrainingStats,
    *,
    hidden: int = 20,
    seed: int = 0,
    learn_centres: bool = False,
    epochs: int | None = None,
    validation_fraction: float = 0.2,
    test_fraction: float = 0.2,
    inputs: list[dict[str, str]] | None = None,
    progress: ProgressFn = no_progress,
) -> TrainedModel:
    """:func:`train_model` (``fast`` optimiser) on statistics: the parts are whole blocks
    (:func:`~sonarcal.core.trainstats.split_blocks`); ``inputs`` (path, sha256, kind) go to meta.

    Raises:
        InputError: no labelled cells before the test part, or invalid hyper-parameters.
    """
    _check_test_fraction(test_fraction)
    blocks = split_blocks(stats, test_fraction, validation_fraction)
    tables = stats.tables(blocks)
    if tables["training"].n_labels == 0:
        raise InputError(
            "the training part of the statistics holds no labelled cells; nothing to learn"
        )
    network = _network(
        hidden,
        optimizer="fast",
        seed=seed,
        learn_centres=learn_centres,
        epochs=epochs,
        learning_rate=None,
        validation_fraction=validation_fraction,
    )
    axis = network.input_axis(stats.sensor)
    train = stats_from_table(axis, tables["training"])
    val_table = tables["validation"]
    val = stats_from_table(axis, val_table) if val_table.n_samples else None
    counts = {"n_train": tables["training"].n_samples, "n_validation": val_table.n_samples}
    network, fit = _concurrently(
        lambda: network.fit_stats(train, val, **counts, grid=stats.grid, progress=progress),
        lambda: _fit_beside_stats(stats, train=train, tables=tables),
    )
    meta = _data_meta(
        seed=seed,
        source={"inputs": inputs, "samples_sha256": _inputs_sha256(inputs or [])},
        n_samples=stats.n_samples,
        transducers=stats.transducers,
        n_labels=sum(t.n_labels for t in tables.values()),
        test_fraction=test_fraction,
        n_test=tables["test"].n_samples,
    )
    return _scored(network, fit, tables, evaluate_table, meta={**meta, "from_statistics": True})


_First = TypeVar("_First")
_Second = TypeVar("_Second")


def _concurrently(
    fit_network: Callable[[], _First], fit_beside: Callable[[], _Second]
) -> tuple[_First, _Second]:
    """The network fitted here while the baselines fit in a thread, in this thread's numpy error
    state (numpy < 2 keeps it per thread): numpy releases the GIL in its array loops, so on two
    cores the two overlap; each result is what fitting one after the other gives (a test
    compares)."""
    state = np.geterr()

    def in_state() -> _Second:
        with np.errstate(**state):
            return fit_beside()

    with ThreadPoolExecutor(max_workers=1) as pool:
        beside = pool.submit(in_state)
        network = fit_network()
        return network, beside.result()


def _fit_beside_samples(
    axis: InputAxis, samples: Samples, *, train: Samples, fitted: Samples
) -> _Fit:
    """What is fitted beside the network on samples: the baselines (on the network's input
    ``axis``) and the cone on the training part ``train``, the fusion policy on ``fitted``
    (every sample before the test part)."""
    stats = stats_from_labels(axis, train.ranges, train.labels)
    return _Fit(
        stats,
        LabelTable.from_samples(train),
        samples.grid,
        samples.sensor,
        fusion=FusionPolicy.learned(
            LabelTable.from_samples(fitted), transducers=len(samples.transducers)
        ),
    )


def _fit_beside_stats(
    stats: TrainingStats, *, train: RangeStats, tables: dict[str, LabelTable]
) -> _Fit:
    """What is fitted beside the network on statistics: the baselines on the training part's
    range statistics ``train`` and its label table, the fusion policy on the training and
    validation tables (``tables``: the parts' label tables)."""
    return _Fit(
        train,
        tables["training"],
        stats.grid,
        stats.sensor,
        fusion=FusionPolicy.learned(
            LabelTable.pooled([tables["training"], tables["validation"]]),
            transducers=len(stats.transducers),
        ),
    )


def _check_test_fraction(test_fraction: float) -> None:
    """InputError unless ``test_fraction`` is in [0, 1)."""
    if not 0.0 <= test_fraction < 1.0:
        raise InputError(f"--test-fraction must be in [0, 1), got {test_fraction!r}")


def _data_meta(
    *,
    seed: int,
    source: dict[str, Any],
    n_samples: int,
    transducers: Sequence[Transducer],
    n_labels: int,
    test_fraction: float,
    n_test: int,
) -> dict[str, Any]:
    """The model's meta about its data: the seed, where the data came from (``source``: the
    samples file's digest or the statistics' inputs), the counts and the transducers."""
    return {
        "seed": seed,
        **source,
        "n_samples": n_samples,
        "transducers": [t.to_json() for t in transducers],
        "n_labels": n_labels,
        "test_fraction": test_fraction,
        "n_test": n_test,
    }


class _Labelled(Protocol):
    @property
    def n_labels(self) -> int: ...


_Part = TypeVar("_Part", bound=_Labelled)


def _scored(
    network: RBFNetwork,
    fit: _Fit,
    parts: Mapping[str, _Part],
    score: Callable[[TrainedModel, _Part], Evaluation],
    *,
    meta: dict[str, Any],
) -> TrainedModel:
    """The fitted ``network`` and ``fit`` with ``meta`` and their scores on every part (samples or
    label tables) by ``score`` (:func:`evaluate_model` or :func:`evaluate_table`); None for a
    part without labels."""
    model = fit.model(network)
    scores = {k: score(model, v).models_json() if v.n_labels else None for k, v in parts.items()}
    return fit.finish(network, meta, scores)


def _network(
    hidden: int,
    *,
    optimizer: Optimizer,
    seed: int,
    learn_centres: bool,
    epochs: int | None,
    learning_rate: float | None,
    validation_fraction: float,
) -> RBFNetwork:
    return RBFNetwork(
        hidden,
        optimizer=optimizer,
        learn_centres=learn_centres,
        learning_rate=DEFAULT_LEARNING_RATE if learning_rate is None else learning_rate,
        epochs=epochs,
        validation_fraction=validation_fraction,
        seed=seed,
    )


class _Fit:
    """What is fitted beside the network on the same training part; the fusion policy's mask
    from every label before the test part (the network's training and validation parts: the
    mask picks cells, and more counts pick them more surely)."""

    def __init__(
        self,
        stats: RangeStats,
        table: LabelTable,
        grid: Grid,
        sensor: SensorLimits,
        *,
        fusion: FusionPolicy,
    ) -> None:
        """``table``: the training part's labels; ``fusion``: the policy learned from the
        labels before the test part."""
        self.grid, self.sensor = grid, sensor
        self.gaussian = GaussianModel().fit_stats(stats, grid, sensor)
        self.histogram = HistogramModel().fit_stats(stats, grid, sensor)
        self.baselines: dict[str, Predictor] = {
            "gaussian": self.gaussian,
            "histogram": self.histogram,
            "base_rate": BaseRateModel().fit_stats(stats, grid, sensor),
            "prior": PriorModel().fit_stats(stats, grid, sensor),
        }
        self.fusion = fusion
        self.cone = fit_cone(table)

    def model(self, network: RBFNetwork) -> TrainedModel:
        return TrainedModel(self.grid, self.sensor, network, self.baselines)

    def finish(
        self, network: RBFNetwork, meta: dict[str, Any], scores: dict[str, Any]
    ) -> TrainedModel:
        """The model with its meta: ``meta``'s counts, the network's fit, ``scores`` per part."""
        gaussian, histogram = self.gaussian, self.histogram
        cone = dict(self.cone)
        cone_fit = cone.pop("fit")
        history = network.history_
        finite_losses = [v for v in history["validation_loss"] if np.isfinite(v)]
        meta = {
            **meta,
            "network": {
                "hyper_parameters": network.hyper_parameters(),
                "ridge": network.ridge_,
                "n_train": network.n_train_,
                "n_validation": network.n_validation_,
                "steps": int(history["step"][-1]),
                "best_validation_loss": min(finite_losses, default=None),
            },
            "training_curve": {k: history[k] for k in ("step", "train_loss", "validation_loss")},
            "scores": scores,
            "baselines": {
                "gaussian": {**gaussian.params_.to_json(), "train_loss": gaussian.train_loss_},
                "histogram": {
                    "rule": "equal-count bins of finite readings, >= min_count each; -inf, +inf "
                    "own bins; (hits + 0.5) / (labelled + 1)",
                    "min_count": histogram.min_count,
                    "max_bins": histogram.max_bins,
                    "n_bins": int(histogram.edges_.shape[0] - 1),
                },
                "base_rate": {
                    "rule": "per cell over the training readings: (hits + 0.5) / (labelled + 1)"
                },
                "prior": {"probability": 0.5},
                "tuned-cone": {
                    "rule": "fitted to the training labels (sonarcal.models.conefit)",
                    **cone_fit,
                },
            },
            "tuned_cone": cone,
        }
        return TrainedModel(self.grid, self.sensor, network, self.baselines, meta, self.fusion)
