"""Byte layout of CDR messages whose strings and sequence lengths are fixed.

ROS 2 serialises messages as CDR (little-endian after a 4-byte encapsulation header; each primitive
aligned to its own size, at most 8, counted from the end of that header; strings and sequences
prefixed by a uint32 length). When every string and sequence of a message has a known length, every
field sits at a fixed offset: then a whole batch of such messages can be written or read at once
with numpy instead of one Python object per message. The layout is derived from the typestore's
field definitions, so it holds for any message type, not only the ones sonarcal writes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype

CDR_HEADER = 4

_PRIMITIVES: dict[str, str] = {
    "bool": "u1",
    "byte": "u1",
    "char": "u1",
    "int8": "i1",
    "uint8": "u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "int64": "<i8",
    "uint64": "<u8",
    "float32": "<f4",
    "float64": "<f8",
}


@dataclass(frozen=True)
class Field:
    """One primitive field (or fixed array of primitives) at a fixed byte offset of the payload."""

    offset: int
    dtype: np.dtype[Any]
    count: int  # 1 for a scalar, n for an array or sequence of n primitives


@dataclass(frozen=True)
class FixedLayout:
    """Where each field of a message type lies, for given string and sequence lengths.

    ``fields`` maps dotted paths (``"pose.pose.position.x"``, ``"transforms.0.header.frame_id"``)
    to primitive fields; ``strings`` maps paths of strings to ``(offset of the length prefix,
    length including the NUL)``; ``sequences`` maps paths of sequences to ``(offset of the uint32
    count, count)``; ``size`` is the payload length including the CDR header.
    """

    msgtype: str
    size: int
    fields: Mapping[str, Field]
    strings: Mapping[str, tuple[int, int]]
    sequences: Mapping[str, tuple[int, int]]


class _Walker:
    def __init__(self, typestore: Any, strings: Mapping[str, str], sequences: Mapping[str, int]):
        self.typestore = typestore
        self.string_values = strings
        self.sequence_lengths = sequences
        self.pos = 0  # relative to the end of the CDR header
        self.fields: dict[str, Field] = {}
        self.strings: dict[str, tuple[int, int]] = {}
        self.sequences: dict[str, tuple[int, int]] = {}

    def align(self, size: int) -> None:
        self.pos += (-self.pos) % size

    def message(self, msgtype: str, prefix: str) -> None:
        _, fielddefs = self.typestore.fielddefs[msgtype]
        for name, (kind, detail) in fielddefs:
            self.node(f"{prefix}{name}", kind, detail)

    def node(self, path: str, kind: Nodetype, detail: Any) -> None:
        if kind == Nodetype.BASE:
            self.base(path, detail[0], count=1)
        elif kind == Nodetype.NAME:
            self.message(detail, f"{path}.")
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (element_kind, element_detail), length = detail
            if kind == Nodetype.SEQUENCE:
                if path not in self.sequence_lengths:
                    raise KeyError(f"length of sequence {path!r} not given")
                length = self.sequence_lengths[path]
                self.align(4)
                self.sequences[path] = (CDR_HEADER + self.pos, length)
                self.pos += 4
            if element_kind == Nodetype.BASE and element_detail[0] in _PRIMITIVES:
                self.base(path, element_detail[0], count=length)
            else:
                for index in range(length):
                    self.node(f"{path}.{index}", element_kind, element_detail)
        else:  # pragma: no cover - rosbags has no other node kinds
            raise TypeError(f"unsupported node kind {kind} at {path}")

    def base(self, path: str, typename: str, *, count: int) -> None:
        if typename in ("string", "wstring"):
            if count != 1:
                raise KeyError(f"arrays of strings are not fixed-layout ({path})")
            value = self.string_values.get(path)
            if value is None:
                raise KeyError(f"value of string {path!r} not given")
            self.align(4)
            length = len(value.encode()) + 1
            self.strings[path] = (CDR_HEADER + self.pos, length)
            self.pos += 4 + length
            return
        dtype = np.dtype(_PRIMITIVES[typename])
        if count:
            self.align(dtype.itemsize)
        self.fields[path] = Field(CDR_HEADER + self.pos, dtype, count)
        self.pos += dtype.itemsize * count


def fixed_layout(
    typestore: Any,
    msgtype: str,
    *,
    strings: Mapping[str, str],
    sequences: Mapping[str, int] | None = None,
) -> FixedLayout:
    """The layout of ``msgtype`` with every string's value and every sequence's length given.

    Raises:
        KeyError: a string or sequence of the type was not given.
    """
    walker = _Walker(typestore, strings, sequences or {})
    walker.message(msgtype, "")
    return FixedLayout(
        msgtype, CDR_HEADER + walker.pos, walker.fields, walker.strings, walker.sequences
    )
