"""Writing ROS 2 MCAP logs: rosbags' schemas and CDR in a batch MCAP writer.

Profile ``ros2``; ``ros2msg`` schemas with their full dependency text (as rosbag2 writes them);
``cdr`` channels carrying ``offered_qos_profiles`` (required by the MCAP ros2 profile, left out by
``mcap_ros2``'s writer) and ``topic_type_hash``; zstd chunks, statistics and a summary, so that
``ros2 bag``, rosbags and Foxglove read the file.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import TracebackType
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_typestore

from ...._version import __version__
from .batchwriter import BatchMcapWriter

_QOS = (
    "- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n"
    "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  avoid_ros_namespace_conventions: false\n"
)
QOS_VOLATILE = _QOS.format(depth=10, durability=2)
QOS_LATCHED = _QOS.format(depth=1, durability=1)  # transient_local, as /tf_static and maps use


def default_typestore() -> Any:
    """The message definitions sonarcal writes: ROS 2 Jazzy."""
    return get_typestore(Stores.ROS2_JAZZY)


class LogWriter:
    """A ROS 2 MCAP log being written to a binary stream; call :meth:`finish` when done.

    Usage: ``channel()`` once per topic, then ``write()`` messages, optionally ``flush()`` so that a
    killed process keeps what was written so far. As a context manager (``with LogWriter(stream)
    as writer:``) it finishes the log when the block ends without an exception; a failed block
    leaves the log unfinished, for the caller's atomic output to discard.
    """

    def __init__(
        self, stream: IO[bytes], *, typestore: Any | None = None, chunk_size: int = 1 << 20
    ):
        self.typestore = typestore if typestore is not None else default_typestore()
        self._writer = BatchMcapWriter(stream, chunk_size=chunk_size)
        self._writer.start(profile="ros2", library=f"sonarcal {__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.messages_written = 0

    def channel(self, topic: str, msgtype: str, *, latched: bool = False) -> int:
        """Register ``topic`` of ``msgtype`` (``pkg/msg/Name``) once; returns its channel id."""
        if topic in self._channels:
            return self._channels[topic]
        if msgtype not in self._schemas:
            text, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = self._writer.register_schema(msgtype, "ros2msg", text.encode())
        metadata = {
            "offered_qos_profiles": QOS_LATCHED if latched else QOS_VOLATILE,
            "topic_type_hash": self.typestore.hash_rihs01(msgtype),
        }
        channel_id = self._writer.register_channel(topic, "cdr", self._schemas[msgtype], metadata)
        self._channels[topic] = channel_id
        return channel_id

    def write(
        self,
        channel_id: int,
        log_time_ns: NDArray[np.int64] | Sequence[int],
        payloads: Sequence[bytes],
    ) -> None:
        """Write messages of one channel; ``header.stamp`` is expected to equal the log time."""
        times = np.asarray(log_time_ns, dtype=np.int64)
        self._writer.add_messages(np.full(times.shape, channel_id), times, payloads)
        self.messages_written += len(payloads)

    def write_interleaved(
        self,
        channel_ids: NDArray[np.int64],
        log_time_ns: NDArray[np.int64],
        payloads: Sequence[bytes],
    ) -> None:
        """Write messages of several channels in log-time order (stable for equal times)."""
        order = np.argsort(log_time_ns, kind="stable")
        ordered = [payloads[i] for i in order.tolist()]
        self._writer.add_messages(channel_ids[order], log_time_ns[order], ordered)
        self.messages_written += len(payloads)

    def serialize(self, message: Any, msgtype: str) -> bytes:
        """CDR bytes of a rosbags message object (for the few messages not written in batches)."""
        return bytes(self.typestore.serialize_cdr(message, msgtype))

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """An MCAP metadata record (string keys and values)."""
        self._writer.add_metadata(name, dict(data))

    def flush(self) -> None:
        """Close the current chunk and flush it to the stream (a killed run keeps it)."""
        self._writer.flush()

    def finish(self) -> None:
        """Write the summary and footer. The stream is not closed."""
        self._writer.finish()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.finish()
