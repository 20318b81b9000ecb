"""Exact copies of range readings, dropped: a message recorded twice (merged bags), or one ring
published on two topics at once, would otherwise be a sample of its own (no path, no hit)."""

from __future__ import annotations

import numpy as np

from .decode import RangeBatch


class ReadingCopies:
    """Drops, window by window, each reading that repeats one already read: the same log time,
    frame and range, on any topic. ``count``: how many it dropped."""

    def __init__(self) -> None:
        self.count = 0
        self._latest: RangeBatch | None = None  # the readings at the newest log time read

    def drop(self, ranges: RangeBatch) -> RangeBatch:
        """``ranges`` (a window's, every topic's, in time order) without the exact copies of a
        reading already read (same log time, frame and range: a message recorded twice, or one
        ring published on two topics at once), counted."""
        before = self._latest
        times = (
            ranges.time_ns if before is None else np.concatenate([before.time_ns, ranges.time_ns])
        )
        if not (np.diff(np.sort(times)) == 0).any():  # no two at one time: no copy
            copy = np.zeros(ranges.time_ns.shape[0], dtype=bool)
        else:
            both = ranges if before is None else RangeBatch.concat([before, ranges])
            joined = np.argsort(times, kind="stable")  # both = joined entries in this order
            order = np.lexsort((both.range_m, both.frame_id, both.time_ns))  # ties: earlier first
            t, f, r = both.time_ns[order], both.frame_id[order], both.range_m[order]
            repeat = np.zeros(order.shape[0], dtype=bool)
            repeat[1:] = (t[1:] == t[:-1]) & (f[1:] == f[:-1]) & (r[1:] == r[:-1])
            at = joined[order[repeat]]  # the copies' places among before's, then ranges'
            offset = 0 if before is None else before.time_ns.shape[0]
            copy = np.zeros(ranges.time_ns.shape[0], dtype=bool)
            copy[at[at >= offset] - offset] = True
        self.count += int(np.count_nonzero(copy))
        kept = ranges.select(~copy) if copy.any() else ranges
        pool = kept if before is None else RangeBatch.concat([before, kept])
        if pool.time_ns.size:
            self._latest = pool.select(pool.time_ns == pool.time_ns.max())
        return kept
