"""Decoding chosen fields of a whole :class:`~sonarcal.rosio.reader.RawBatch` at once with numpy.

The walk follows the type's field definitions from the typestore exactly as rosbags' generated CDR
deserialiser does (same alignment rules: each primitive aligned to its size relative to the end of
the 4-byte encapsulation header, the same shortcuts after sequences), but for all messages of the
batch together: a field's position is one integer while the messages share a layout (same string
and sequence lengths) and an array of per-message positions where they differ. Every message is
walked to its end and checked the way rosbags checks it (bounds, string terminators, size); one that
fails is decoded by rosbags alone, which raises if it is really bad. Fields inside sequences (and
whole sequences or sub-messages) come from rosbags message objects, one per message.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.serde import SerdeError
from rosbags.typesys.store import Typestore

from ..errors import LogError
from .reader import RawBatch
from .schemas import undefined_types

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


class _UnsupportedError(Exception):
    """A type the vectorised walk does not handle (wstring, float128): decode with rosbags."""


@dataclass(frozen=True)
class _Field:
    path: tuple[str, ...]  # raw field names and element indices
    kind: str  # "prim", "string", "array" (whole fixed primitive array), "object"
    base: str  # primitive type name for prim/array, "" otherwise
    fast: bool  # reachable without crossing a sequence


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


def _fields_of(store: Typestore, typename: str) -> list[tuple[str, Any]]:
    try:
        return cast("list[tuple[str, Any]]", store.fielddefs[typename][1])
    except KeyError:
        raise LogError(f"the typestore does not define {typename}") from None


def _resolve(store: Typestore, msgtype: str, dotted: str) -> _Field:
    """Classify the field path ``dotted`` of ``msgtype``; LogError if it does not exist."""
    parts = dotted.split(".")
    desc: Any = (Nodetype.NAME, msgtype)
    fast = True
    path: list[str] = []
    for i, part in enumerate(parts):
        node, detail = desc
        if node == Nodetype.NAME:
            fields = dict(_fields_of(store, detail))
            name = part if part in fields else part.rstrip("_")
            if name not in fields:
                raise LogError(
                    f"{msgtype} has no field {dotted!r} ({detail} has: {', '.join(fields)})"
                )
            desc = fields[name]
            path.append(name)
        elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE) and part.isdigit():
            if node == Nodetype.ARRAY and int(part) >= detail[1]:
                raise LogError(f"{dotted!r}: index {part} is past the {detail[1]} elements")
            fast = fast and node == Nodetype.ARRAY
            desc = detail[0]
            path.append(part)
        else:
            raise LogError(f"{msgtype} has no field {'.'.join(parts[: i + 1])!r}")
    node, detail = desc
    if node == Nodetype.BASE and detail[0] == "string":
        return _Field(tuple(path), "string", "", fast)
    if node == Nodetype.BASE and detail[0] in SIZE:
        return _Field(tuple(path), "prim", detail[0], fast)
    if node == Nodetype.ARRAY and detail[0][0] == Nodetype.BASE and detail[0][1][0] in SIZE:
        return _Field(tuple(path), "array", detail[0][1][0], fast)
    return _Field(tuple(path), "object", "", False)


def leaf_fields(store: Typestore, msgtype: str) -> list[str]:
    """Every field path of ``msgtype`` that :func:`decode_fields` decodes without rosbags."""
    out: list[str] = []

    def visit(typename: str, prefix: str) -> None:
        for name, (node, detail) in _fields_of(store, typename):
            path = f"{prefix}{name}"
            if node == Nodetype.NAME:
                visit(detail, f"{path}.")
            elif node == Nodetype.BASE or (
                node == Nodetype.ARRAY and detail[0][0] == Nodetype.BASE
            ):
                out.append(path)

    visit(msgtype, "")
    return out


class _Walk:
    """One vectorised pass over messages of one endianness (rows of a batch)."""

    def __init__(
        self,
        store: Typestore,
        buf: np.ndarray,
        base: np.ndarray,
        dlen: np.ndarray,
        *,
        little: bool,
        wanted: dict[tuple[str, ...], _Field],
    ) -> None:
        self.store, self.buf, self.base, self.dlen = store, buf, base, dlen
        self.order = "<" if little else ">"
        self.ok = np.ones(len(base), bool)
        self.wanted = wanted
        self.dmin = int(dlen.min()) if len(dlen) else 0
        self.values: dict[tuple[str, ...], Any] = {}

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

    def _read(
        self, rows: np.ndarray | None, pos: Pos, base_type: str, count: int = 1
    ) -> np.ndarray:
        size = SIZE[base_type] * count
        self._check(rows, pos + size)
        base = self.base if rows is None else self.base[rows]
        starts = base + pos
        limit = len(self.buf) - size
        if len(starts) and int(np.max(starts)) > limit:
            starts = np.minimum(starts, max(limit, 0))
        if size == 1:
            raw = self.buf[starts][:, None]
        else:
            span = _AR[size] if size in _AR else np.arange(size, dtype=np.int64)
            raw = self.buf[starts[:, None] + span]
        dtype = np.dtype(self.order + DTYPE[base_type])
        values = raw.view(dtype)
        if base_type == "bool":
            values = values != 0
        elif not dtype.isnative:
            values = values.astype(dtype.newbyteorder("="))
        result: np.ndarray = values if count > 1 else values[:, 0]
        return result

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
        fields = _fields_of(store, typename)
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
                        self.values[path] = self._read(rows, pos, detail[0])
                    size = SIZE[detail[0]]
                    self._check(rows, pos + size)
                    pos, aligned = pos + size, size
                else:
                    raise _UnsupportedError(detail[0])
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
                raise _UnsupportedError(sub[1][0])
            size = SIZE[sub[1][0]]
            if path in self.wanted:
                self.values[path] = self._read(rows, pos, sub[1][0], n)
            for idx in range(n):
                if (*path, str(idx)) in self.wanted:
                    self.values[(*path, str(idx))] = self._read(rows, pos + idx * size, sub[1][0])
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
                raise _UnsupportedError(sub[1][0])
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


def _strings(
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
        rows = np.arange(width, dtype=np.int64)
        raw = np.ascontiguousarray(buf[starts[sel][:, None] + rows]).view(f"S{width}")[:, 0]
        try:
            out[sel] = raw.astype(f"<U{width}")
        except UnicodeDecodeError:
            try:
                out[sel] = np.char.decode(raw, "utf-8")
            except UnicodeDecodeError:
                bad[sel] = True
    return out, bad


_PLANS: weakref.WeakKeyDictionary[Typestore, dict[tuple[str, tuple[str, ...]], list[_Field]]] = (
    weakref.WeakKeyDictionary()
)


def _plan(store: Typestore, msgtype: str, fields: tuple[str, ...]) -> list[_Field]:
    cache = _PLANS.setdefault(store, {})
    key = (msgtype, fields)
    if key not in cache:
        missing = undefined_types(store, msgtype)
        if missing:
            raise LogError(
                f"the definition of {msgtype} uses undefined types: {', '.join(missing)}"
            )
        cache[key] = [_resolve(store, msgtype, f) for f in fields]
    return cache[key]


def _empty(field: _Field, n: int) -> np.ndarray:
    if field.kind == "string":
        return np.empty(n, dtype="<U1")
    if field.kind == "object":
        return np.empty(n, dtype=object)
    dtype = bool if field.base == "bool" else np.dtype(DTYPE[field.base])
    return np.empty(n, dtype=dtype)


def _get(obj: Any, path: tuple[str, ...]) -> Any:
    for part in path:
        obj = obj[int(part)] if part.isdigit() else getattr(obj, part)
    return obj


def decode_fields(
    batch: RawBatch, typestore: Typestore, fields: Sequence[str]
) -> dict[str, np.ndarray]:
    """Decode ``fields`` (dotted paths like ``"header.stamp.sec"``) of every message in ``batch``.

    Returns one array per field, message order as in the batch: primitives as their numpy type
    (bool, int8…uint64, float32/float64), strings as a numpy ``str`` array (trailing NUL characters
    inside a string are dropped), a whole fixed-size primitive array as ``(k, n)``; anything inside
    or made of sequences or sub-messages as an object array of rosbags values.

    Raises:
        LogError: a field the type lacks, or a message that does not decode as ``batch.msgtype``.
    """
    plan = dict(zip(fields, _plan(typestore, batch.msgtype, tuple(fields)), strict=True))
    n = len(batch)
    out = {name: _empty(f, n) for name, f in plan.items()}
    if n == 0:
        return out
    invalid = _fast_pass(batch, typestore, plan=plan, out=out)
    if any(not f.fast for f in plan.values()) or np.any(invalid):
        _slow(batch, typestore, plan=plan, invalid=invalid, out=out)
    return out


def _fast_pass(
    batch: RawBatch, store: Typestore, *, plan: dict[str, _Field], out: dict[str, np.ndarray]
) -> np.ndarray:
    """Fill the fast fields of ``out``; the mask of messages left for rosbags."""
    buf, offsets, lengths = batch.buffer, batch.offsets, batch.lengths
    head_ok = lengths >= 4
    first = buf[np.where(head_ok, offsets, 0)]
    endian = buf[np.where(head_ok, offsets + 1, 0)]
    head_ok &= (first == 0) & (endian <= 1)
    invalid = ~head_ok
    fast = {name: f for name, f in plan.items() if f.fast}
    if fast:
        for little in (True, False):
            rows = np.nonzero(head_ok & ((endian == 1) == little))[0]
            if len(rows):
                bad = _walk_rows(batch, store, rows=rows, little=little, fast=fast, out=out)
                invalid[rows[bad]] = True
    return invalid


def needs_rosbags(batch: RawBatch, typestore: Typestore, fields: Sequence[str]) -> np.ndarray:
    """(k,) bool: messages whose ``fields`` the vectorised walk cannot decode (for tests, tools)."""
    plan = dict(zip(fields, _plan(typestore, batch.msgtype, tuple(fields)), strict=True))
    out = {name: _empty(f, len(batch)) for name, f in plan.items()}
    invalid = _fast_pass(batch, typestore, plan=plan, out=out)
    if any(not f.fast for f in plan.values()):
        invalid[:] = True
    return invalid


def _walk_rows(
    batch: RawBatch,
    store: Typestore,
    *,
    rows: np.ndarray,
    little: bool,
    fast: dict[str, _Field],
    out: dict[str, np.ndarray],
) -> np.ndarray:
    """Decode ``rows`` of one endianness into ``out``; a mask of rows that need rosbags."""
    all_rows = len(rows) == len(batch)
    base = batch.offsets[rows] + 4
    dlen = batch.lengths[rows] - 4
    walk = _Walk(
        store, batch.buffer, base, dlen, little=little, wanted={f.path: f for f in fast.values()}
    )
    try:
        end = walk.struct(batch.msgtype, 0, (), None)
    except _UnsupportedError:
        return np.ones(len(rows), bool)
    walk.ok &= end + 3 >= dlen
    for name, f in fast.items():
        value = walk.values[f.path]
        if f.kind == "string":
            starts, nbytes = value
            keep = walk.ok.copy()
            text, bad = _strings(batch.buffer, starts[keep], nbytes[keep])
            if bad.any():
                walk.ok[np.nonzero(keep)[0][bad]] = False
            if text.dtype.itemsize > out[name].dtype.itemsize:
                out[name] = out[name].astype(text.dtype)
            out[name][rows[keep]] = text
        elif all_rows and walk.ok.all():
            out[name] = np.ascontiguousarray(value)
        else:
            if f.kind == "array" and out[name].ndim == 1:
                out[name] = np.zeros((len(batch), value.shape[1]), value.dtype)
            out[name][rows] = value
    return np.asarray(~walk.ok)


def _column(f: _Field, items: list[Any]) -> np.ndarray:
    """Values from rosbags objects as the array type the fast path would give."""
    if f.kind == "object":
        column = np.empty(len(items), dtype=object)
        for j, item in enumerate(items):
            column[j] = item
        return column
    if f.kind == "string":
        return np.array(items, dtype=str)
    if f.kind == "array":
        return np.array(items)
    return np.array(items, dtype=_empty(f, 0).dtype)


def _slow(
    batch: RawBatch,
    store: Typestore,
    *,
    plan: dict[str, _Field],
    invalid: np.ndarray,
    out: dict[str, np.ndarray],
) -> None:
    """Fill fields and messages the vectorised walk could not, from rosbags message objects."""
    every = any(not f.fast for f in plan.values())
    need = np.arange(len(batch)) if every else np.nonzero(invalid)[0]
    values: dict[str, list[Any]] = {name: [] for name in plan}
    rows: dict[str, list[int]] = {name: [] for name in plan}
    for i in need.tolist():
        try:
            message = store.deserialize_cdr(batch.payload(i), batch.msgtype)
        except SerdeError as err:
            raise LogError(
                f"message {i} of {batch.topic} (log time {int(batch.log_time[i])} ns) does not "
                f"decode as {batch.msgtype}: {err}"
            ) from err
        for name, f in plan.items():
            if f.fast and not invalid[i]:
                continue
            try:
                values[name].append(_get(message, f.path))
            except (IndexError, AttributeError) as err:
                raise LogError(f"message {i} of {batch.topic} has no {name} ({err})") from err
            rows[name].append(i)
    for name, f in plan.items():
        if not rows[name]:
            continue
        column = _column(f, values[name])
        target = out[name]
        if f.kind == "string" and column.dtype.itemsize > target.dtype.itemsize:
            target = target.astype(column.dtype)
        if f.kind == "array" and target.ndim == 1:
            target = np.zeros((len(batch), *column.shape[1:]), column.dtype)
        target[np.array(rows[name], np.int64)] = column
        out[name] = target
