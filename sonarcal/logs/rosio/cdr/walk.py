"""A vectorised walk over CDR payloads of one message type, following rosbags' rules exactly.

The walk mirrors rosbags' generated deserialiser (``rosbags.serde.cdr``): each primitive aligned
to its size relative to the end of the 4-byte encapsulation header, only where rosbags' running
alignment says so (after sequences too), strings with a length prefix that counts the NUL. It runs
over many messages at once: a position is one integer while the messages share a layout, an array
of per-message positions where string or sequence lengths differ. Every read is bounds-checked per
message; a message that fails is marked in ``ok`` (the caller hands it to rosbags).
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

from ....errors import LogError

SIZE = {
    "bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
    "int32": 4, "uint32": 4, "int64": 8, "uint64": 8, "float32": 4, "float64": 8,
}  # fmt: skip
DTYPE = {
    "bool": "u1", "byte": "i1", "char": "u1", "int8": "i1", "uint8": "u1", "int16": "i2",
    "uint16": "u2", "int32": "i4", "uint32": "u4", "int64": "i8", "uint64": "u8",
    "float32": "f4", "float64": "f8",
}  # fmt: skip
_AR = {n: np.arange(n, dtype=np.int64) for n in (1, 2, 4, 8)}

Pos = int | np.ndarray


class UnsupportedError(Exception):
    """A type the vectorised walk does not handle (wstring, float128): decode with rosbags."""


def _align(desc: Any, store: Typestore) -> int:
    node, detail = desc
    if node == Nodetype.BASE:
        return 4 if detail[0] == "string" else SIZE.get(detail[0], 1)
    if node == Nodetype.NAME:
        return _align(store.fielddefs[detail][1][0][1], store)
    if node == Nodetype.ARRAY:
        return _align(detail[0], store)
    return 4


def _align_after(desc: Any, store: Typestore) -> int:
    node, detail = desc
    if node == Nodetype.BASE:
        return 1 if detail[0] == "string" else SIZE.get(detail[0], 1)
    if node == Nodetype.NAME:
        return _align_after(store.fielddefs[detail][1][-1][1], store)
    if node == Nodetype.ARRAY:
        return _align_after(detail[0], store)
    return min(4, _align_after(detail[0], store))


def fields_of(store: Typestore, typename: str) -> list[tuple[str, Any]]:
    try:
        return cast("list[tuple[str, Any]]", store.fielddefs[typename][1])
    except KeyError:
        raise LogError(f"the typestore does not define {typename}") from None


class Walk:
    """One vectorised pass over messages of one endianness (rows of a batch)."""

    def __init__(
        self,
        store: Typestore,
        buf: np.ndarray,
        base: np.ndarray,
        dlen: np.ndarray,
        *,
        little: bool,
        wanted: frozenset[tuple[str, ...]],
    ) -> None:
        self.store, self.buf, self.base, self.dlen = store, buf, base, dlen
        self.order = "<" if little else ">"
        self.ok = np.ones(len(base), bool)
        self.wanted = wanted
        self.dmin = int(dlen.min()) if len(dlen) else 0
        self.base_max = int(base.max()) if len(base) else 0
        self.values: dict[tuple[str, ...], Any] = {}
        self.deferred: list[tuple[tuple[str, ...], int, str, int]] = []

    # positions are relative to the end of the encapsulation header; rows=None means every message

    def _check(self, rows: np.ndarray | None, end: Pos) -> None:
        """Mark messages whose data ends before ``end``."""
        if isinstance(end, int) and end <= (self.dmin if rows is None else 0):
            return
        dlen = self.dlen if rows is None else self.dlen[rows]
        bad = end > dlen
        if np.any(bad):
            self._fail(rows, bad)

    def _fail(self, rows: np.ndarray | None, bad: np.ndarray) -> None:
        if rows is None:
            self.ok &= ~bad
        else:
            self.ok[rows[bad]] = False

    def _convert(self, raw: np.ndarray, base_type: str, count: int) -> np.ndarray:
        """``(k, size)`` contiguous bytes as ``(k,)`` values (``(k, count)`` for arrays)."""
        dtype = np.dtype(self.order + DTYPE[base_type])
        values: np.ndarray = raw.view(dtype)
        if base_type == "bool":
            values = values != 0
        elif not dtype.isnative:
            values = values.astype(dtype.newbyteorder("="))
        return values if count > 1 else values[:, 0]

    def _gather(self, rows: np.ndarray | None, pos: Pos, size: int) -> np.ndarray:
        """``(k, size)`` bytes at ``pos`` of each message (clipped into the buffer)."""
        base = self.base if rows is None else self.base[rows]
        starts = base + pos
        limit = len(self.buf) - size
        top = self.base_max + pos if rows is None and isinstance(pos, int) else None
        if len(starts) and (top if top is not None else int(np.max(starts))) > limit:
            starts = np.minimum(starts, max(limit, 0))
        if size == 1:
            single: np.ndarray = self.buf[starts][:, None]
            return single
        return byte_rows(self.buf, starts, size)

    def _read(
        self, rows: np.ndarray | None, pos: Pos, base_type: str, count: int = 1
    ) -> np.ndarray:
        size = SIZE[base_type] * count
        self._check(rows, pos + size)
        return self._convert(self._gather(rows, pos, size), base_type, count)

    def _field(
        self, rows: np.ndarray | None, pos: Pos, base_type: str, path: tuple[str, ...],
        count: int = 1,
    ) -> None:  # fmt: skip
        """Read a wanted field; at a position all messages share, later and in one gather."""
        if rows is None and isinstance(pos, int):
            self._check(rows, pos + SIZE[base_type] * count)
            self.deferred.append((path, pos, base_type, count))
        else:
            self.values[path] = self._read(rows, pos, base_type, count)

    def finish(self) -> None:
        """Read the deferred fields: one gather of the byte span they cover."""
        if not self.deferred:
            return
        lo = min(pos for _, pos, _, _ in self.deferred)
        hi = max(pos + SIZE[t] * n for _, pos, t, n in self.deferred)
        block = self._gather(None, lo, hi - lo)
        for path, pos, base_type, count in self.deferred:
            size = SIZE[base_type] * count
            raw = np.ascontiguousarray(block[:, pos - lo : pos - lo + size])
            self.values[path] = self._convert(raw, base_type, count)
        self.deferred.clear()

    @staticmethod
    def _collapse(pos: Pos) -> Pos:
        if isinstance(pos, np.ndarray) and len(pos) and pos.min() == pos.max():
            return int(pos[0])
        return pos

    def _string(self, rows: np.ndarray | None, pos: Pos, path: tuple[str, ...]) -> Pos:
        length = self._read(rows, pos, "uint32").astype(np.int64)
        end = pos + 4 + length
        self._check(rows, end)
        base = self.base if rows is None else self.base[rows]
        last = np.clip(base + end - 1, 0, len(self.buf) - 1)
        bad = (length < 1) | (self.buf[last] != 0)
        if np.any(bad):
            self._fail(rows, bad)
        if path in self.wanted:
            self.values[path] = (base + pos + 4, np.maximum(length - 1, 0))
        return self._collapse(end)

    def struct(self, typename: str, pos: Pos, prefix: tuple[str, ...],
               rows: np.ndarray | None) -> Pos:  # fmt: skip
        """Walk one (nested) message starting at ``pos``; the position after it."""
        store = self.store
        fields = fields_of(store, typename)
        aligned = 8
        for i, (name, desc) in enumerate(fields):
            path = (*prefix, name)
            node, detail = desc
            if node == Nodetype.NAME:
                pos = self.struct(detail, pos, path, rows)
                aligned = _align_after(desc, store)
            elif node == Nodetype.BASE:
                if detail[0] == "string":
                    pos = self._string(rows, pos, path)
                    aligned = 1
                elif detail[0] in SIZE:
                    if path in self.wanted:
                        self._field(rows, pos, detail[0], path)
                    size = SIZE[detail[0]]
                    self._check(rows, pos + size)
                    pos, aligned = pos + size, size
                else:
                    raise UnsupportedError(detail[0])
            elif node == Nodetype.ARRAY:
                pos, aligned = self._array(path, detail, pos, rows)
            else:
                pos, aligned = self._sequence(path, detail, pos, rows)
            if i + 1 < len(fields) and aligned < (nxt := _align(fields[i + 1][1], store)):
                pos = (pos + nxt - 1) & -nxt
                aligned = nxt
        return pos

    def _array(self, path: tuple[str, ...], detail: Any, pos: Pos,
               rows: np.ndarray | None) -> tuple[Pos, int]:  # fmt: skip
        sub, n = detail
        if sub[0] == Nodetype.BASE and sub[1][0] == "string":
            for idx in range(n):
                if idx:
                    pos = (pos + 3) & -4
                pos = self._string(rows, pos, (*path, str(idx)))
            return pos, 1
        if sub[0] == Nodetype.BASE:
            if sub[1][0] not in SIZE:
                raise UnsupportedError(sub[1][0])
            size = SIZE[sub[1][0]]
            if path in self.wanted:
                self._field(rows, pos, sub[1][0], path, n)
            for idx in range(n):
                if (*path, str(idx)) in self.wanted:
                    self._field(rows, pos + idx * size, sub[1][0], (*path, str(idx)))
            self._check(rows, pos + n * size)
            return pos + n * size, size
        before, after = _align(sub, self.store), _align_after(sub, self.store)
        for idx in range(n):
            if before > after:
                pos = (pos + before - 1) & -before
            pos = self.struct(sub[1], pos, (*path, str(idx)), rows)
        return pos, after

    def _sequence(self, path: tuple[str, ...], detail: Any, pos: Pos,
                  rows: np.ndarray | None) -> tuple[Pos, int]:  # fmt: skip
        sub = detail[0]
        count = self._read(rows, pos, "uint32").astype(np.int64)
        pos = pos + 4
        is_string = sub[0] == Nodetype.BASE and sub[1][0] == "string"
        if is_string:
            minimum = 5
        elif sub[0] == Nodetype.BASE:
            if sub[1][0] not in SIZE:
                raise UnsupportedError(sub[1][0])
            minimum = SIZE[sub[1][0]]
        else:
            minimum = 1
        self._check(rows, pos + count * minimum)
        dlen = self.dlen if rows is None else self.dlen[rows]
        count = np.where(pos + count * minimum <= dlen, count, 0)  # garbage counts: walk nothing
        if sub[0] == Nodetype.BASE and not is_string:
            size = SIZE[sub[1][0]]
            before = _align(sub, self.store)
            if before > 4:  # rosbags: 4-aligned after the count; pad only before elements
                pos = np.where(count > 0, (pos + before - 1) & -before, pos)
            return self._collapse(pos + count * size), before
        pos = np.broadcast_to(pos, count.shape).astype(np.int64)
        if is_string:
            for e in range(int(count.max(initial=0))):
                act = np.nonzero(count > e)[0]
                sub_rows = act if rows is None else rows[act]
                p = (pos[act] + 3) & -4
                pos[act] = self._string(sub_rows, p, ())
            return self._collapse(pos), 1
        before = _align(sub, self.store)
        static = self.store.get_msgdef(sub[1]).size_cdr
        if static:
            step = (static + before - 1) & -before
            start = (pos + before - 1) & -before
            end = start + (count - 1) * step + static
            self._check(rows, np.where(count > 0, end, 0))
            pos = np.where(count > 0, end, pos)
        else:
            for e in range(int(count.max(initial=0))):
                act = np.nonzero(count > e)[0]
                sub_rows = act if rows is None else rows[act]
                p = (pos[act] + before - 1) & -before
                pos[act] = np.broadcast_to(self.struct(sub[1], p, path, sub_rows), act.shape)
        return self._collapse(pos), min(4, _align_after(sub, self.store))


def byte_rows(buf: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """``(k, width)`` copies of ``buf[starts[i] : starts[i] + width]`` (all inside ``buf``)."""
    if width < 8 or width > len(buf):
        span = _AR[width] if width in _AR else np.arange(width, dtype=np.int64)
        gathered: np.ndarray = buf[starts[:, None] + span]
        return gathered
    # rows of an overlapping window view: one small copy per row, no index array
    windows = np.ndarray((len(buf) - width + 1, width), np.uint8, buf, 0, (1, 1))
    picked: np.ndarray = windows[starts]
    return picked


def strings(
    buf: np.ndarray, starts: np.ndarray, nbytes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """UTF-8 strings ``buf[starts[i] : starts[i] + nbytes[i]]`` as a numpy str array, and a mask
    of those that are not valid UTF-8 (left empty)."""
    n = len(starts)
    widest = int(nbytes.max(initial=0))
    out = np.empty(n, dtype=f"<U{max(widest, 1)}")
    bad = np.zeros(n, bool)
    for width in np.unique(nbytes).tolist():
        sel = nbytes == width
        if width == 0:
            out[sel] = ""
            continue
        raw = np.ascontiguousarray(byte_rows(buf, starts[sel], width)).view(f"S{width}")[:, 0]
        try:
            out[sel] = raw.astype(f"<U{width}")
        except UnicodeDecodeError:
            try:
                out[sel] = np.char.decode(raw, "utf-8")
            except UnicodeDecodeError:
                bad[sel] = True
    return out, bad
