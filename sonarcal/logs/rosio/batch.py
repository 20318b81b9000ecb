"""A batch of one topic's undecoded messages: what the reader yields and the CDR decoder reads."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class RawBatch:
    """Undecoded messages of one topic, sorted by log time (stable).

    ``log_time``: (k,) int64 ns. Payload ``i`` (CDR, with its 4-byte encapsulation header) is
    ``buffer[offsets[i] : offsets[i] + lengths[i]]``; ``buffer`` is uint8 and may be shared with
    other topics' batches of the same window (it is the window's whole decompressed chunk data: to
    keep a batch beyond its window, keep :meth:`compact` of it, or better its decoded arrays).
    """

    topic: str
    msgtype: str
    log_time: np.ndarray
    buffer: np.ndarray
    offsets: np.ndarray
    lengths: np.ndarray

    def __len__(self) -> int:
        return len(self.log_time)

    def payload(self, i: int) -> bytes:
        """Payload ``i`` as bytes."""
        start = int(self.offsets[i])
        return self.buffer[start : start + int(self.lengths[i])].tobytes()

    def payloads(self) -> list[bytes]:
        """Every payload as bytes (one object per message: for slow paths only)."""
        view = memoryview(self.buffer.data)
        return [
            bytes(view[o : o + n])
            for o, n in zip(self.offsets.tolist(), self.lengths.tolist(), strict=True)
        ]

    def compact(self) -> RawBatch:
        """The same batch with a buffer of its own payloads only."""
        return RawBatch._gathered([self])

    @staticmethod
    def concat(batches: Sequence[RawBatch]) -> RawBatch:
        """One batch of the messages of ``batches`` (one topic), sorted by log time (stable)."""
        return batches[0] if len(batches) == 1 else RawBatch._gathered(batches)

    @staticmethod
    def _gathered(batches: Sequence[RawBatch]) -> RawBatch:
        """The messages of ``batches`` in a buffer of their payloads only, sorted by log time.

        The buffer is gathered one slice per message: a per-byte gather index would cost 8 bytes
        per payload byte, and allocating it per batch is slow under Dask's allocator settings
        (docs/fleet.md).
        """
        pieces = [
            batch.buffer[o:e]
            for batch in batches
            for o, e in zip(
                batch.offsets.tolist(), (batch.offsets + batch.lengths).tolist(), strict=True
            )
        ]
        buffer = np.concatenate(pieces) if pieces else np.zeros(0, np.uint8)
        log_time = np.concatenate([batch.log_time for batch in batches])
        lengths = np.concatenate([batch.lengths for batch in batches]).astype(np.int64)
        offsets = np.zeros(lengths.size, np.int64)
        np.cumsum(lengths[:-1], out=offsets[1:])
        if log_time.size > 1 and np.any(log_time[1:] < log_time[:-1]):
            order = np.argsort(log_time, kind="stable")
            log_time, offsets, lengths = log_time[order], offsets[order], lengths[order]
        first = batches[0]
        return RawBatch(first.topic, first.msgtype, log_time, buffer, offsets, lengths)

    @staticmethod
    def from_payloads(
        topic: str, msgtype: str, log_time: Sequence[int] | np.ndarray, payloads: Sequence[bytes]
    ) -> RawBatch:
        """A batch holding ``payloads`` (as given, not re-sorted) at ``log_time`` (ns)."""
        lengths = np.fromiter(map(len, payloads), np.int64, len(payloads))
        offsets = np.zeros(len(payloads), np.int64)
        np.cumsum(lengths[:-1], out=offsets[1:])
        buffer = np.frombuffer(b"".join(payloads), np.uint8)
        return RawBatch(topic, msgtype, np.asarray(log_time, np.int64), buffer, offsets, lengths)
