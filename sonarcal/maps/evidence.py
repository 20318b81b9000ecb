"""The evidence one reading gives each cell: its model's log-odds against the model's base rate.

Independent-opinion Bayes with a map prior of 0.5 adds, per reading, ``logit P(c | s) −
logit P(c)``, where ``P(c)`` is the prior the sensor model itself was made with. For an
Elfes-style model built with prior 0.5 that term is 0; a model learned from sense-and-drive
samples has its own base rate: a cell a reading says nothing about gets the frequency of hits
among labelled cells (≈ 0.05–0.1), not 0.5, and adding ``logit`` of that for every reading marks
every cell around the robot free. By the law of total probability the prior at each place of the
sensor grid is ``P(c) = E_s[P(c | s)]`` over the readings the robot takes: :class:`BaseRate`
accumulates the model's mean output over the readings being converted, and :class:`Evidence`
subtracts its log-odds (``reading_prior = "readings"``, the default of ``convert``); ``"0.5"``
adds plain ``logit P(c | s)``. docs/convert.md gives the measured difference.

A learned model's :class:`~sonarcal.models.support.FusionPolicy` then keeps that evidence to the
cells where the reading carries information, tempers it, and drops a no-echo reading's
(docs/maps.md measures each step).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..models.modelfile import Predictor
from ..models.support import FusionPolicy
from .fusion import logodds

FloatArray = NDArray[np.float64]
ReadingPrior = Literal["readings", "0.5"]
READING_PRIORS: tuple[ReadingPrior, ...] = ("readings", "0.5")


class BaseRate:
    """The running mean (cells, cells) of a predictor's output over the readings added; exactly
    the output where it never changed (a sum's rounding would leave a model that says the same
    for every reading, as the base-rate model does, evidence of ±1e-16 per reading)."""

    def __init__(self, predictor: Predictor) -> None:
        self.predictor = predictor
        self.count = 0
        self._sum: FloatArray | None = None
        self._low: FloatArray | None = None
        self._high: FloatArray | None = None

    def add(self, ranges: FloatArray) -> None:
        """Add readings (n,) metres."""
        if ranges.shape[0] == 0:
            return
        grids = self.predictor.predict(ranges)
        total, low, high = grids.sum(axis=0), grids.min(axis=0), grids.max(axis=0)
        if self._sum is None or self._low is None or self._high is None:
            self._sum, self._low, self._high = total, low, high
        else:
            self._sum = self._sum + total
            self._low, self._high = np.minimum(self._low, low), np.maximum(self._high, high)
        self.count += ranges.shape[0]

    def mean(self) -> FloatArray | None:
        """The mean output, or None before any reading."""
        if self._sum is None or self._low is None or self._high is None:
            return None
        return np.where(self._low == self._high, self._low, self._sum / self.count)


class Evidence:
    """Per-reading evidence ``logodds(P(c | s)) − logodds(base)`` of one predictor.

    Args:
        predictor: the sensor model.
        base: (cells, cells) the base rate to subtract, or None for 0.5 (nothing subtracted).
        policy: the cells, temper and no-echo rule it is fused with; None: every cell, fully.
    """

    def __init__(
        self, predictor: Predictor, base: FloatArray | None, policy: FusionPolicy | None = None
    ) -> None:
        self.predictor = predictor
        self.base_logodds = None if base is None else logodds(base)
        self.policy = policy

    def __call__(self, ranges: FloatArray) -> FloatArray:
        """(n, cells, cells) log-odds evidence of readings (n,) metres."""
        return self.of_probabilities(self.predictor.predict(ranges), ranges)

    def of_probabilities(self, probabilities: FloatArray, ranges: FloatArray) -> FloatArray:
        """Evidence of this model's sensor grids (n, cells, cells) for readings (n,) metres."""
        lo = logodds(probabilities)
        if self.base_logodds is not None:
            lo -= self.base_logodds
        if self.policy is not None:
            lo *= self.policy.weights()
            if not self.policy.no_echo:
                lo[np.isposinf(ranges)] = 0.0
        return lo


class RoutedEvidence:
    """The evidence of several models, each for the readings routed to it (one model per
    transducer: :mod:`sonarcal.maps.serving`); one part serves every reading.

    Args:
        parts: one :class:`Evidence` per model, in the models' order (their policies alike).
    """

    def __init__(self, parts: Sequence[Evidence]) -> None:
        self.parts = tuple(parts)

    @property
    def policy(self) -> FusionPolicy | None:
        return self.parts[0].policy

    def grids(self, ranges: FloatArray, route: NDArray[np.int64]) -> tuple[FloatArray, FloatArray]:
        """``(probabilities, evidence)``, each (n, cells, cells), of readings (n,) metres, reading
        ``i`` by part ``route[i]``."""
        if len(self.parts) == 1:
            p = self.parts[0].predictor.predict(ranges)
            return p, self.parts[0].of_probabilities(p, ranges)
        p = lo = np.zeros(0)
        for index, part in enumerate(self.parts):
            rows = route == index
            if not rows.any():
                continue
            own = part.predictor.predict(ranges[rows])
            if not p.size:
                p = np.empty((ranges.shape[0], *own.shape[1:]))
                lo = np.empty_like(p)
            p[rows] = own
            lo[rows] = part.of_probabilities(own, ranges[rows])
        return p, lo

    def __call__(self, ranges: FloatArray, route: NDArray[np.int64]) -> FloatArray:
        """(n, cells, cells) evidence of readings (n,) metres routed by ``route`` (n,)."""
        return self.grids(ranges, route)[1]
