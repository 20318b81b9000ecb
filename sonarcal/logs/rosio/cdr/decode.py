"""Decoding chosen fields of a whole :class:`~sonarcal.logs.rosio.batch.RawBatch` at once with
numpy.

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
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

from ....errors import LogError
from ..batch import RawBatch
from .schemas import DECODE_ERRORS, undefined_types
from .walk import DTYPE, SIZE, UnsupportedError, Walk, fields_of, strings


@dataclass(frozen=True)
class _Field:
    path: tuple[str, ...]  # raw field names and element indices
    kind: str  # "prim", "string", "array" (whole fixed primitive array), "object"
    base: str  # primitive type name for prim/array, "" otherwise
    fast: bool  # reachable without crossing a sequence


def _resolve(store: Typestore, msgtype: str, dotted: str) -> _Field:
    """Classify the field path ``dotted`` of ``msgtype``; LogError if it does not exist."""
    parts = dotted.split(".")
    desc: Any = (Nodetype.NAME, msgtype)
    fast = True
    path: list[str] = []
    for i, part in enumerate(parts):
        node, detail = desc
        if node == Nodetype.NAME:
            fields = dict(fields_of(store, detail))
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
        for name, (node, detail) in fields_of(store, typename):
            path = f"{prefix}{name}"
            if node == Nodetype.NAME:
                visit(detail, f"{path}.")
            elif node == Nodetype.BASE or (
                node == Nodetype.ARRAY and detail[0][0] == Nodetype.BASE
            ):
                out.append(path)

    visit(msgtype, "")
    return out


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
    walk = Walk(
        store,
        batch.buffer,
        base,
        dlen,
        little=little,
        wanted=frozenset(f.path for f in fast.values()),
    )
    try:
        end = walk.struct(batch.msgtype, 0, (), None)
        walk.finish()
    except UnsupportedError:
        return np.ones(len(rows), bool)
    walk.ok &= end + 3 >= dlen
    for name, f in fast.items():
        value = walk.values[f.path]
        if f.kind == "string":
            starts, nbytes = value
            keep = walk.ok.copy()
            text, bad = strings(batch.buffer, starts[keep], nbytes[keep])
            if bad.any():
                walk.ok[np.nonzero(keep)[0][bad]] = False
            if all_rows and walk.ok.all():
                out[name] = text
                continue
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
        except DECODE_ERRORS as err:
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
