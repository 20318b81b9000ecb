"""An intact MCAP file's topic names from its summary's Channel records alone.

Opening a file for reading parses its whole summary and checks every chunk's header (~6 ms for a
10 MB log here, a page read per chunk); grouping a fleet's logs into recordings needs only their
topic names, which the summary offsets locate in a few kilobytes at the file's end.
"""

from __future__ import annotations

import mmap
import zlib
from pathlib import Path

from mcap.records import Channel, Footer, Header, SummaryOffset

from .records import (
    FOOTER_SIZE,
    MAGIC,
    OP_CHANNEL,
    OP_FOOTER,
    OP_HEADER,
    OP_SUMMARY_OFFSET,
    MalformedError,
    parse,
    record_header,
)


def summary_topics(path: Path) -> frozenset[str] | None:
    """The topics of ``path``'s summary Channel records; None unless the file is a ``ros2``
    MCAP file with a footer, a summary whose CRC holds and summary offsets naming its channels
    (then open the file to read it, intact or not). Raises OSError as ``open`` does."""
    with path.open("rb") as f:
        if path.stat().st_size < 2 * len(MAGIC) + FOOTER_SIZE:
            return None
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        return _channel_topics(mm)
    except MalformedError:
        return None
    finally:
        mm.close()


def _channel_topics(mm: mmap.mmap) -> frozenset[str] | None:
    size = len(mm)
    footer = size - len(MAGIC) - FOOTER_SIZE
    if mm[: len(MAGIC)] != MAGIC or mm[size - len(MAGIC) :] != MAGIC:
        return None
    opcode, body, end = record_header(mm, len(MAGIC), size)
    if opcode != OP_HEADER or parse(Header, mm, body, end).profile != "ros2":
        return None
    opcode, body, end = record_header(mm, footer, size - len(MAGIC))
    if opcode != OP_FOOTER:
        return None
    where = parse(Footer, mm, body, end)
    if not 0 < where.summary_start <= where.summary_offset_start <= footer:
        return None
    if where.summary_crc and zlib.crc32(mm[where.summary_start : footer + 25]) != where.summary_crc:
        return None
    groups = _summary_offsets(mm, where.summary_offset_start, footer)
    if OP_CHANNEL not in groups:
        return None
    start, stop = groups[OP_CHANNEL]
    if not where.summary_start <= start <= stop <= where.summary_offset_start:
        return None
    topics = set()
    while start < stop:
        opcode, body, start = record_header(mm, start, stop)
        if opcode == OP_CHANNEL:
            topics.add(parse(Channel, mm, body, start).topic)
    return frozenset(topics)


def _summary_offsets(mm: mmap.mmap, pos: int, stop: int) -> dict[int, tuple[int, int]]:
    """Opcode -> (start, end) of each group of summary records the offsets name."""
    groups = {}
    while pos < stop:
        opcode, body, pos = record_header(mm, pos, stop)
        if opcode == OP_SUMMARY_OFFSET:
            group = parse(SummaryOffset, mm, body, pos)
            groups[group.group_opcode] = (group.group_start, group.group_start + group.group_length)
    return groups
