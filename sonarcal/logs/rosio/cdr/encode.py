"""Batch CDR encoding with numpy for messages of a fixed layout (see :mod:`.layout`).

A batch of ``k`` messages of one type with the same strings is one ``(k, size)`` byte array: the
template (CDR header, string prefixes and bytes) is tiled and each numeric field written into its
column range at once. The result equals ``typestore.serialize_cdr`` message by message (tested).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...topics import GRID_TYPE, TF_TYPE
from .layout import FixedLayout, fixed_layout

_CDR_LE = b"\x00\x01\x00\x00"


class BatchEncoder:
    """Encodes batches of one message type whose strings (and sequence lengths) never change."""

    def __init__(
        self,
        typestore: Any,
        msgtype: str,
        *,
        strings: Mapping[str, str],
        sequences: Mapping[str, int] | None = None,
        constants: Mapping[str, ArrayLike] | None = None,
    ):
        """``constants``: values of fields that are the same in every message (others default 0)."""
        self.layout: FixedLayout = fixed_layout(
            typestore, msgtype, strings=strings, sequences=sequences
        )
        template = np.zeros(self.layout.size, dtype=np.uint8)
        template[:4] = np.frombuffer(_CDR_LE, dtype=np.uint8)
        for path, (offset, length) in self.layout.strings.items():
            template[offset : offset + 4] = np.frombuffer(np.uint32(length).tobytes(), np.uint8)
            encoded = strings[path].encode() + b"\x00"
            template[offset + 4 : offset + 4 + length] = np.frombuffer(encoded, dtype=np.uint8)
        for offset, length in self.layout.sequences.values():
            template[offset : offset + 4] = np.frombuffer(np.uint32(length).tobytes(), np.uint8)
        self._template = template
        for path, value in (constants or {}).items():
            self._write(template[np.newaxis, :], path, value)

    def _write(self, rows: NDArray[np.uint8], path: str, values: ArrayLike) -> None:
        field = self.layout.fields[path]
        width = field.dtype.itemsize * field.count
        column = np.ascontiguousarray(
            np.broadcast_to(np.asarray(values, dtype=field.dtype), (rows.shape[0], field.count))
            if field.count > 1
            else np.broadcast_to(np.asarray(values, dtype=field.dtype), (rows.shape[0],))
        )
        rows[:, field.offset : field.offset + width] = column.view(np.uint8).reshape(-1, width)

    def encode(self, k: int, values: Mapping[str, ArrayLike]) -> list[bytes]:
        """``k`` payloads; ``values[path]`` is a scalar or (k,) (or (k, count) for arrays)."""
        rows = np.tile(self._template, (k, 1))
        for path, value in values.items():
            self._write(rows, path, value)
        flat = rows.tobytes()
        size = self.layout.size
        return [flat[i : i + size] for i in range(0, k * size, size)]


def yaw_quaternion(yaw: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(z, w) of the unit quaternion of a rotation by ``yaw`` radians about +z (x = y = 0)."""
    half = 0.5 * np.asarray(yaw, dtype=np.float64)
    return np.sin(half), np.cos(half)


def ros_stamp(time_ns: NDArray[np.int64]) -> dict[str, NDArray[np.int64]]:
    """``builtin_interfaces/Time`` fields of log times (k,) ns: ``sec`` and ``nanosec`` (k,)."""
    return {"sec": time_ns // 10**9, "nanosec": time_ns % 10**9}


def transform_encoder(typestore: Any, parent: str, *children: str) -> BatchEncoder:
    """An encoder of TFMessages each holding one transform per child: ``children``'s poses in
    ``parent`` (one child: ``/tf``'s body pose; all of a robot's mounts: one ``/tf_static``)."""
    strings = {}
    for j, child in enumerate(children):
        strings[f"transforms.{j}.header.frame_id"] = parent
        strings[f"transforms.{j}.child_frame_id"] = child
    return BatchEncoder(
        typestore, TF_TYPE, strings=strings, sequences={"transforms": len(children)}
    )


def transform_values(time_ns: NDArray[np.int64], poses: NDArray[np.float64]) -> dict[str, Any]:
    """What :func:`transform_encoder`'s messages carry: planar poses (k, 3), or (k, n, 3) for n
    children, at times (k,) ns."""
    poses = poses.reshape(poses.shape[0], -1, 3)
    stamp = ros_stamp(time_ns)
    out: dict[str, Any] = {}
    for j in range(poses.shape[1]):
        qz, qw = yaw_quaternion(poses[:, j, 2])
        out |= {
            f"transforms.{j}.header.stamp.sec": stamp["sec"],
            f"transforms.{j}.header.stamp.nanosec": stamp["nanosec"],
            f"transforms.{j}.transform.translation.x": poses[:, j, 0],
            f"transforms.{j}.transform.translation.y": poses[:, j, 1],
            f"transforms.{j}.transform.rotation.z": qz,
            f"transforms.{j}.transform.rotation.w": qw,
        }
    return out


def grid_encoder(typestore: Any, frame: str, cells: int) -> BatchEncoder:
    """An encoder of axis-aligned OccupancyGrids of ``cells`` cells in ``frame``."""
    return BatchEncoder(
        typestore,
        GRID_TYPE,
        strings={"header.frame_id": frame},
        sequences={"data": cells},
        constants={"info.origin.orientation.w": 1.0},
    )


def grid_values(
    time_ns: NDArray[np.int64], resolution: float, grids: NDArray[np.int8], origin: ArrayLike
) -> dict[str, Any]:
    """What :func:`grid_encoder`'s messages carry: grids (k, height, width) of 0–100 / -1 at times
    (k,) ns, cells of ``resolution`` m, corners ``origin`` (k, 2) or (2,) m."""
    k, height, width = grids.shape
    corner = np.broadcast_to(np.asarray(origin, dtype=np.float64), (k, 2))
    stamp = ros_stamp(time_ns)
    return {
        "header.stamp.sec": stamp["sec"],
        "header.stamp.nanosec": stamp["nanosec"],
        "info.map_load_time.sec": stamp["sec"],
        "info.map_load_time.nanosec": stamp["nanosec"],
        "info.resolution": resolution,
        "info.width": width,
        "info.height": height,
        "info.origin.position.x": corner[:, 0],
        "info.origin.position.y": corner[:, 1],
        "data": grids.reshape(k, -1),
    }
