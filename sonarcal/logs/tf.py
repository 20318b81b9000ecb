"""Static transform trees (``/tf_static``, and ``/tf`` while constant) flattened to the plane.

Each edge is ``parent → child`` with the child's pose in the parent as ``[x, y, yaw]`` (z, roll and
pitch dropped: sonarcal's grids are planar). :meth:`StaticTree.pose` chains edges through any
intermediate frames, up or down the tree.

A transform on ``/tf`` (:meth:`StaticTree.add_tf`) is static while it keeps its first value (a
sonar mount that a RosAria-style driver republishes on ``/tf``); once it changes (``odom →
base_link``) it is dynamic: dropped from the tree and never static again in this run. A
``/tf_static`` transform of the same child wins over ``/tf``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..core import se2

FloatArray = NDArray[np.float64]
TF_TOLERANCE = (
    1e-6  # metres and radians: a /tf transform within this of its first value is unchanged
)


@dataclass
class StaticTree:
    """Frames connected by static transforms; the latest ``/tf_static`` transform of a child wins.

    ``varying``: child frames whose ``/tf`` transform changed (dynamic, not in the tree).
    """

    _parent: dict[str, tuple[str, FloatArray]] = field(default_factory=dict)
    _from_tf: set[str] = field(default_factory=set)
    varying: set[str] = field(default_factory=set)

    def add(self, parent: str, child: str, pose: FloatArray) -> None:
        """Record ``child``'s pose (3,) in ``parent``. Leading slashes are ignored (tf2 does)."""
        child = child.lstrip("/")
        self._parent[child] = (parent.lstrip("/"), np.asarray(pose, dtype=np.float64))
        self._from_tf.discard(child)

    def add_tf(self, parent: str, child: str, pose: FloatArray) -> None:
        """Record a ``/tf`` transform: static until a value differs from its first (then gone)."""
        child, parent = child.lstrip("/"), parent.lstrip("/")
        if child in self.varying:
            return
        current = self._parent.get(child)
        if current is None:
            self._parent[child] = (parent, np.asarray(pose, dtype=np.float64))
            self._from_tf.add(child)
        elif child in self._from_tf and not _same(current, parent, pose):
            del self._parent[child]
            self._from_tf.discard(child)
            self.varying.add(child)

    @property
    def frames(self) -> set[str]:
        """Every frame named by a transform."""
        return set(self._parent) | {parent for parent, _ in self._parent.values()}

    def _in_root(self, frame: str) -> tuple[str, FloatArray]:
        """The root of ``frame``'s tree and the pose (3,) of ``frame`` in it."""
        pose = np.zeros(3)
        seen = {frame}
        while frame in self._parent:
            parent, edge = self._parent[frame]
            if parent in seen:
                break  # a cycle in a malformed log: stop rather than loop forever
            pose = se2.compose(edge, pose)
            seen.add(parent)
            frame = parent
        return frame, pose

    def root(self, frame: str) -> str:
        """The frame at the top of ``frame``'s chain of transforms (``frame`` itself if none)."""
        return self._in_root(frame.lstrip("/"))[0]

    def via_tf(self, frame: str) -> bool:
        """Whether ``frame``'s chain to its root crosses a ``/tf`` edge (not known constant yet)."""
        frame = frame.lstrip("/")
        seen = set()
        while frame in self._parent and frame not in seen:
            if frame in self._from_tf:
                return True
            seen.add(frame)
            frame = self._parent[frame][0]
        return False

    def pose(self, frame: str, in_frame: str) -> FloatArray | None:
        """Pose (3,) of ``frame`` expressed in ``in_frame``; None when they are not connected."""
        root, pose = self._in_root(frame.lstrip("/"))
        other_root, other_pose = self._in_root(in_frame.lstrip("/"))
        if root != other_root:
            return None
        return se2.compose(se2.invert(other_pose), pose)


def _same(edge: tuple[str, FloatArray], parent: str, pose: FloatArray) -> bool:
    """Whether ``edge`` (parent, pose (3,)) is ``parent``, ``pose`` within :data:`TF_TOLERANCE`."""
    delta = np.asarray(pose, dtype=np.float64) - edge[1]
    delta[2] = float(se2.wrap_angle(delta[2]))
    return edge[0] == parent and bool(np.all(np.abs(delta) <= TF_TOLERANCE))
