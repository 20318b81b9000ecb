"""The one map score: truth coarsened to the map's lattice, AUC, Brier, called shares, observed."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sonarcal.maps.mapscore import auc, score_map, scores, truth_on_lattice
from sonarcal.maps.truth import TruthMap


def _truth() -> TruthMap:
    """20 × 20 cells of 0.05 m from (0, 0): free, one obstacle cell, the top row outside."""
    data = np.zeros((20, 20), dtype=np.int8)
    data[2, 7] = 100  # x 0.35–0.40, y 0.10–0.15: lattice cell col 1, row 0
    data[9, 4] = 100  # x 0.20–0.25, y 0.45–0.50: wholly in col 0, row 1 (touches col 1's edge)
    data[19, :] = -1  # y 0.95–1.0 outside the room: lattice row 3 is of unknown truth
    return TruthMap(data, np.zeros(3), 0.05)


def test_auc_by_hand() -> None:
    # pairs (occupied, free): (.9,.5) 1, (.9,.1) 1, (.5,.5) ½, (.5,.1) 1 → 3.5 / 4
    assert auc(np.array([0.9, 0.5, 0.5, 0.1]), np.array([True, True, False, False])) == 0.875
    assert auc(np.array([0.5, 0.5]), np.array([True, False])) == 0.5
    assert np.isnan(auc(np.array([0.5, 0.2]), np.array([True, True])))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0.0, 0.25, 0.5, 0.75, 1.0]), st.booleans()), min_size=2))
def test_auc_equals_pair_counting(rows: list[tuple[float, bool]]) -> None:
    p = np.array([r[0] for r in rows])
    y = np.array([r[1] for r in rows])
    pos, neg = p[y], p[~y]
    if pos.size == 0 or neg.size == 0:
        return
    brute = np.mean(
        [1.0 if a > b else 0.5 if a == b else 0.0 for a, b in itertools.product(pos, neg)]
    )
    assert auc(p, y) == pytest.approx(brute)


def test_truth_on_lattice_by_hand() -> None:
    cells, labels = truth_on_lattice(_truth(), np.zeros(3), 0.25)
    got = {(int(c), int(r)): int(v) for (c, r), v in zip(cells, labels, strict=True)}
    # rows 0–2, cols 0–3 known (row 3 mixes free and outside; col 4 and row 4 lie outside)
    assert set(got) == {(c, r) for c in range(4) for r in range(3)}
    assert {k for k, v in got.items() if v == 1} == {(1, 0), (0, 1)}


def test_truth_on_a_shifted_and_turned_lattice() -> None:
    # the odom frame 0.25 m right of map, turned by π/2: map point (x, y) is odom (y, 0.25 − x)
    map_from_odom = np.array([0.25, 0.0, np.pi / 2])
    cells, labels = truth_on_lattice(_truth(), map_from_odom, 0.25)
    occupied = {(int(c), int(r)) for (c, r), v in zip(cells, labels, strict=True) if v == 1}
    # map cell (0.35–0.40, 0.10–0.15) → odom x 0.10–0.15, y −0.15…−0.10: col 0, row −1;
    # map cell (0.20–0.25, 0.45–0.50) → odom x 0.45–0.50, y 0.0–0.05: col 1, row 0
    assert occupied == {(0, -1), (1, 0)}


def test_score_map_by_hand() -> None:
    # the fused map covers cols 0–1, rows 0–1 (origin 0, 0); the truth's 12 cells are known:
    # occupied (1, 0), (0, 1); the rest free
    prob = np.array([[0.2, 0.9], [0.6, 0.4]])  # [row, col]
    observed = np.array([[True, True], [True, False]])
    s = score_map(prob, observed, np.zeros(2), 0.25, truth=_truth(), map_from_odom=np.zeros(3))
    # p over the 12 cells: occupied 0.9, 0.6; free 0.2 (0, 0), 0.5 ((1, 1) unobserved), 0.5 × 8
    assert s["cells"] == 12
    assert s["occupied_cells"] == 2
    assert s["free_cells"] == 10
    assert s["observed_cells"] == 3
    assert s["observed"] == pytest.approx(3 / 12)
    assert s["auc"] == pytest.approx(1.0)  # both occupied above every free cell
    brier = ((0.9 - 1) ** 2 + (0.6 - 1) ** 2 + 0.2**2 + 9 * 0.25) / 12
    assert s["brier"] == pytest.approx(brier)
    assert s["occupied_called_occupied"] == 1.0
    assert s["free_called_free"] == 1.0  # the one observed free cell, 0.2


def test_scores_called_shares_and_ties() -> None:
    p = np.array([0.7, 0.5, 0.3, 0.6, 0.5])
    occupied = np.array([True, True, False, False, False])
    observed = np.array([True, True, True, True, False])
    s = scores(p, occupied, observed)
    # occupied observed: 0.7 > .5 yes, 0.5 no → ½; free observed: 0.3 yes, 0.6 no → ½
    assert s["occupied_called_occupied"] == 0.5
    assert s["free_called_free"] == 0.5
    # pairs: (.7: .3 .6 .5) 3; (.5: .3 → 1, .6 → 0, .5 → ½) 1.5 → 4.5 / 6
    assert s["auc"] == pytest.approx(0.75)
    assert s["brier"] == pytest.approx((0.09 + 0.25 + 0.09 + 0.36 + 0.25) / 5)
