"""The grids file of SPEC §3: occupancy grids, transforms and copied ground truth as ROS 2 MCAP.

Written like the simulated log (:mod:`sonarcal.logs.simlog`): the plain ``mcap`` writer with
rosbags' schemas (:class:`~sonarcal.logs.rosio.mcap.writer.LogWriter`), every message
batch-encoded with numpy (:class:`~sonarcal.logs.rosio.cdr.encode.BatchEncoder`).
``header.stamp`` equals the log time. Messages are queued and written per window in log-time
order (:meth:`GridsWriter.flush`).

Topics (all OccupancyGrids axis-aligned in their frame, ``info.origin`` the corner of cell (0, 0)):

- ``/sonarcal/sensor_grid``: each reading's sensor grid, frame = the Range message's frame,
  origin ``(−c/2·res, −c/2·res)`` (centred on the sensor, x along its boresight);
- ``/sonarcal/local_map``: the robot-centred map, frame = the body (``base_link``), origin
  ``(−L/2·res, −L/2·res)``;
- ``/sonarcal/map``: the odom map, frame = the odometry's frame (``odom``), origin its corner;
- ``/tf``: ``odom`` → body; ``/tf_static``: copied from the input, plus identity mounts it lacks.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..logs.rosio.cdr.encode import (
    BatchEncoder,
    grid_encoder,
    grid_values,
    transform_encoder,
    transform_values,
)
from ..logs.rosio.mcap.writer import LogWriter
from ..logs.topics import (
    GRID_TYPE,
    LOCAL_MAP_TOPIC,
    MAP_TOPIC,
    SENSOR_GRID_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TF_TYPE,
)

FloatArray = NDArray[np.float64]


class Decimator:
    """Keeps at most one message per ``period_ns`` bucket of log time (the first in it)."""

    def __init__(self, period_ns: int) -> None:
        self.period = max(int(period_ns), 1)
        self.last_bucket = -1

    def keep(self, time_ns: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Which of the messages (k,), in time order, to keep."""
        buckets = time_ns // self.period
        first = np.concatenate([[True], buckets[1:] != buckets[:-1]]) & (buckets > self.last_bucket)
        if buckets.size:
            self.last_bucket = max(self.last_bucket, int(buckets[-1]))
        return first


class GridsWriter:
    """Queues the grids file's messages and writes them to a :class:`LogWriter`."""

    def __init__(self, writer: LogWriter) -> None:
        self.writer = writer
        self.counts: dict[str, int] = {}
        self._ids: dict[str, int] = {}
        for topic, msgtype, latched in (
            (SENSOR_GRID_TOPIC, GRID_TYPE, False),
            (LOCAL_MAP_TOPIC, GRID_TYPE, False),
            (MAP_TOPIC, GRID_TYPE, True),
            (TF_TOPIC, TF_TYPE, False),
            (TF_STATIC_TOPIC, TF_TYPE, True),
        ):
            self.channel(topic, msgtype, latched=latched)
        self._grid_encoders: dict[tuple[str, int], BatchEncoder] = {}
        self._tf_encoders: dict[tuple[str, str], BatchEncoder] = {}
        self._channels: list[NDArray[np.int64]] = []
        self._times: list[NDArray[np.int64]] = []
        self._payloads: list[bytes] = []

    def channel(self, topic: str, msgtype: str, *, latched: bool = False) -> int:
        """The channel of ``topic`` (registered on first use)."""
        self.counts.setdefault(topic, 0)
        if topic not in self._ids:
            self._ids[topic] = self.writer.channel(topic, msgtype, latched=latched)
        return self._ids[topic]

    def _queue(self, topic: str, time_ns: NDArray[np.int64], payloads: Sequence[bytes]) -> None:
        self._channels.append(np.full(len(payloads), self._ids[topic], dtype=np.int64))
        self._times.append(np.asarray(time_ns, dtype=np.int64))
        self._payloads.extend(payloads)
        self.counts[topic] = self.counts.get(topic, 0) + len(payloads)

    def grids(
        self,
        topic: str,
        frame: str,
        time_ns: NDArray[np.int64],
        values: NDArray[np.int8],
        *,
        resolution: float,
        origin: FloatArray,
    ) -> None:
        """OccupancyGrids (k, height, width) int8 at times (k,), their corners ``origin`` (k, 2)
        or (2,) metres in ``frame`` (axis-aligned)."""
        k, height, width = values.shape
        if k == 0:
            return
        key = (frame, height * width)
        if key not in self._grid_encoders:
            self._grid_encoders[key] = grid_encoder(self.writer.typestore, frame, height * width)
        payloads = self._grid_encoders[key].encode(
            k, grid_values(time_ns, resolution, values, origin)
        )
        self._queue(topic, time_ns, payloads)

    def transforms(
        self, topic: str, time_ns: NDArray[np.int64], poses: FloatArray, parent: str, child: str
    ) -> None:
        """TFMessages (k,) with one transform each: ``child``'s planar pose (k, 3) in ``parent``."""
        k = time_ns.shape[0]
        if k == 0:
            return
        key = (parent, child)
        if key not in self._tf_encoders:
            self._tf_encoders[key] = transform_encoder(self.writer.typestore, parent, child)
        values = transform_values(time_ns, poses)
        self._queue(topic, time_ns, self._tf_encoders[key].encode(k, values))

    def raw(self, topic: str, time_ns: NDArray[np.int64], payloads: Sequence[bytes]) -> None:
        """Messages copied as they are (the topic must have been registered with channel())."""
        if len(payloads):
            self._queue(topic, time_ns, payloads)

    def flush(self) -> None:
        """Write everything queued, in log-time order."""
        if not self._payloads:
            return
        self.writer.write_interleaved(
            np.concatenate(self._channels), np.concatenate(self._times), self._payloads
        )
        self._channels, self._times, self._payloads = [], [], []
