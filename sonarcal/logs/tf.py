"""Static transform trees (``/tf_static``) flattened to the plane.

Each edge is ``parent → child`` with the child's pose in the parent as ``[x, y, yaw]`` (z, roll and
pitch dropped: sonarcal's grids are planar). :meth:`StaticTree.pose` chains edges through any
intermediate frames, up or down the tree.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..core import se2

FloatArray = NDArray[np.float64]


@dataclass
class StaticTree:
    """Frames connected by static transforms; the latest transform of a child wins."""

    _parent: dict[str, tuple[str, FloatArray]] = field(default_factory=dict)

    def add(self, parent: str, child: str, pose: FloatArray) -> None:
        """Record ``child``'s pose (3,) in ``parent``. Leading slashes are ignored (tf2 does)."""
        self._parent[child.lstrip("/")] = (parent.lstrip("/"), np.asarray(pose, dtype=np.float64))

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

    def pose(self, frame: str, in_frame: str) -> FloatArray | None:
        """Pose (3,) of ``frame`` expressed in ``in_frame``; None when they are not connected."""
        root, pose = self._in_root(frame.lstrip("/"))
        other_root, other_pose = self._in_root(in_frame.lstrip("/"))
        if root != other_root:
            return None
        return se2.compose(se2.invert(other_pose), pose)
