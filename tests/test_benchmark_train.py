"""The train benchmark's rivals and references do what they claim (benchmarks/train.py)."""

from __future__ import annotations

import numpy as np

from benchmarks.train import least_squares_at, minibatch_delta
from sonarcal.core.samples import UNKNOWN
from sonarcal.models.network import RBFNetwork
from sonarcal.models.synthetic import synthetic_samples


def _brier(net: RBFNetwork, samples: object) -> float:
    seen = samples.labels != UNKNOWN  # type: ignore[attr-defined]
    p = net.predict(samples.ranges)  # type: ignore[attr-defined]
    return float(np.mean((p[seen] - samples.labels[seen]) ** 2))  # type: ignore[attr-defined]


def test_ridge_least_squares_from_the_samples_reproduces_the_fast_fit() -> None:
    """The same optimum from the raw samples as ``fast`` finds from its statistics (which place
    the readings on a lattice of 1/32 of a centre spacing, so not to the last digit)."""
    samples = synthetic_samples(4000, rng=np.random.default_rng(3))
    test = synthetic_samples(2000, rng=np.random.default_rng(6))
    fast = RBFNetwork().fit(samples)
    again = least_squares_at(fast, samples)
    np.testing.assert_array_equal(again.widths_, fast.widths_)
    np.testing.assert_allclose(again.predict(test.ranges), fast.predict(test.ranges), atol=5e-3)
    assert abs(_brier(again, test) - _brier(fast, test)) < 1e-4
    assert np.abs(again.weights_ - fast.weights_).max() > 0  # solved anew, not copied


def test_the_minibatch_delta_rule_learns_and_keeps_its_best_epoch() -> None:
    samples = synthetic_samples(4000, rng=np.random.default_rng(4))
    test = synthetic_samples(2000, rng=np.random.default_rng(5))
    net, curve = minibatch_delta(RBFNetwork(), samples, gamma=0.004, epochs=4)
    assert len(curve["validation_loss"]) == 5  # the start and one per epoch
    assert curve["validation_loss"][0] == 0.25  # every output 0.5 on 0/1 labels
    assert min(curve["validation_loss"][1:]) < 0.23
    assert curve["seconds"] == sorted(curve["seconds"])
    untrained = RBFNetwork.from_parameters(
        net.axis_, net.grid_, net.centres_, np.full(20, 0.5) * net.axis_.spacing, 0 * net.weights_
    )
    assert _brier(net, test) < _brier(untrained, test) - 0.01
