"""Static transform chains, through intermediate frames and across branches."""

from __future__ import annotations

import numpy as np

from sonarcal.core import se2
from sonarcal.logs.tf import StaticTree


def test_chain_through_an_intermediate_frame() -> None:
    tree = StaticTree()
    tree.add("base_footprint", "base_link", np.array([0.0, 0.0, 0.0]))
    tree.add("base_link", "sonar_mount", np.array([0.2, 0.1, np.pi / 2]))
    tree.add("/sonar_mount", "sonar", np.array([0.05, 0.0, 0.0]))
    pose = tree.pose("sonar", "base_footprint")
    np.testing.assert_allclose(pose, [0.2, 0.15, np.pi / 2], atol=1e-12)


def test_across_branches_and_inverse() -> None:
    tree = StaticTree()
    tree.add("base_link", "left", np.array([0.0, 0.2, 0.5]))
    tree.add("base_link", "right", np.array([0.0, -0.2, -0.5]))
    left_in_right = tree.pose("left", "right")
    expected = se2.compose(se2.invert(np.array([0.0, -0.2, -0.5])), np.array([0.0, 0.2, 0.5]))
    np.testing.assert_allclose(left_in_right, expected)
    back = tree.pose("right", "left")
    np.testing.assert_allclose(se2.compose(left_in_right, back), np.zeros(3), atol=1e-12)


def test_unconnected_frames_and_identity() -> None:
    tree = StaticTree()
    tree.add("base_link", "sonar", np.array([0.1, 0.0, 0.0]))
    assert tree.pose("sonar", "elsewhere") is None
    np.testing.assert_array_equal(tree.pose("elsewhere", "elsewhere"), np.zeros(3))
    assert tree.frames == {"base_link", "sonar"}


def test_a_cycle_does_not_hang() -> None:
    tree = StaticTree()
    tree.add("a", "b", np.array([1.0, 0.0, 0.0]))
    tree.add("b", "a", np.array([1.0, 0.0, 0.0]))
    assert tree.pose("a", "zzz") is None
