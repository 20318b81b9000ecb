"""``info``'s list of a log's transducers: each range source's readings per transducer frame.

Every topic of a range-source type (``sensor_msgs/Range``, PointCloud and PointCloud2 rings,
p2os ``SonarArray``; :mod:`sonarcal.logs.sources`) is decoded as ``extract`` and ``convert``
decode it, and each transducer frame is placed as they place it (:class:`~sonarcal.logs.stream.
SensorFrames`): by ``/tf_static`` or a constant ``/tf``, else by the ring geometry (``ring``;
``pioneer3dx`` when ring topics are read without one), else nowhere (the body origin).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.ring import Ring, pioneer3dx
from ..logs.decode import RangeBatch, add_static_transforms
from ..logs.rosio import LogFile, RawBatch
from ..logs.sources import SUPPORTED, RangeSource
from ..logs.stream import SensorFrames
from ..logs.tf import StaticTree
from ..logs.topics import RANGE_TYPE, natural_key
from .description import TransducerEntry, TransducerPose


class TransducerTable:
    """Collects a log's range-source batches and transforms; :meth:`entries` lists them."""

    def __init__(self, log: LogFile, ring: Ring | None) -> None:
        topics = {
            t: i.msgtype
            for t, i in log.topics().items()
            if i.msgtype in SUPPORTED and i.message_encoding == "cdr"
        }
        defaulted = ring is None and any(m != RANGE_TYPE for m in topics.values())
        self.ring = pioneer3dx() if defaulted else ring
        self.sources = {
            t: RangeSource(t, m, log.typestore_for(t), None if m == RANGE_TYPE else self.ring)
            for t, m in topics.items()
        }
        self.times: dict[str, list[NDArray[np.int64]]] = {t: [] for t in topics}
        self.payloads: dict[str, list[bytes]] = {t: [] for t in topics}
        self.tree = StaticTree()

    def add(self, batch: RawBatch) -> None:
        """A batch of one of the range-source topics (:attr:`sources`), copied (a batch's buffer
        is its window's) and decoded at the end: cheaper than window by window."""
        self.times[batch.topic].append(batch.log_time)
        self.payloads[batch.topic] += batch.payloads()

    def add_transforms(self, messages: list[Any], *, on_tf: bool) -> None:
        """Decoded ``TFMessage``\\ s of ``/tf_static`` or (``on_tf``) ``/tf``."""
        add_static_transforms(self.tree, messages, on_tf=on_tf)

    def entries(self, body: str) -> list[TransducerEntry]:
        """One entry per transducer frame of each topic, frames in natural order (``sonar_2``
        before ``sonar_10``): its pose in ``body`` (x, y m, heading rad) and where it came from
        (``tf``, ``ring NAME`` or None: unplaced), its readings, rate (Hz, over its own first to
        last reading), no-echo share and empty readings (ring slots without a reading)."""
        out = []
        for topic, payloads in self.payloads.items():
            if not payloads:
                continue
            source = self.sources[topic]
            times = np.concatenate(self.times[topic])
            batch = RawBatch.from_payloads(topic, source.msgtype, times, payloads)
            ranges = source.decode(batch, lambda f: self.tree.pose(f, body))
            out += self._topic_entries(topic, ranges, source, body)
        return out

    def _topic_entries(
        self, topic: str, ranges: RangeBatch, source: RangeSource, body: str
    ) -> list[TransducerEntry]:
        frames = SensorFrames(ring=self.ring)
        frames.index(np.asarray([*ranges.frame_id.tolist(), *source.empty], dtype=str))
        mounts = frames.resolve(self.tree, body)
        from_tf = set(frames.frames) - set(frames.untransformed(self.tree, body))
        unplaced = frames.unmounted()
        ring_name = None if self.ring is None else f"ring {self.ring.name}"
        out = []
        order = sorted(range(len(frames.frames)), key=lambda i: natural_key(frames.frames[i]))
        for frame, mount in ((frames.frames[i], mounts[i]) for i in order):
            pick = ranges.frame_id == frame
            times, values = ranges.time_ns[pick], ranges.range_m[pick]
            span = float(times.max() - times.min()) / 1e9 if times.size > 1 else 0.0
            where = "tf" if frame in from_tf else (None if frame in unplaced else ring_name)
            out.append(
                TransducerEntry(
                    topic=topic,
                    frame_id=frame,
                    pose=None if where is None else _pose(mount),
                    pose_from=where,
                    readings=int(times.size),
                    rate_hz=round((times.size - 1) / span, 3) if span > 0 else None,
                    no_echo_share=float(np.mean(values == np.inf)) if values.size else None,
                    empty_readings=source.empty.get(frame, 0),
                )
            )
        return out

    def empty_messages(self) -> dict[str, int]:
        """SonarArray topics with messages that held no range, and how many (after entries)."""
        return {t: s.empty_messages for t, s in self.sources.items() if s.empty_messages}


def _pose(mount: np.ndarray) -> TransducerPose:
    x, y, heading = (float(v) for v in mount)
    return TransducerPose(x, y, heading)
