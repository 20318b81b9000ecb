"""Bulk field decoding against rosbags' ``deserialize_cdr`` as the oracle, with random messages.

Messages of each type are generated from the typestore's own field definitions (random numbers of
every primitive type, random strings of varying length, random sequence lengths), serialised by
rosbags (little- and big-endian), decoded together by ``decode_fields`` and compared value by value
with what rosbags decodes from each payload alone.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

from sonarcal.errors import LogError
from sonarcal.logs.rosio import RawBatch, decode_fields, leaf_fields
from sonarcal.logs.rosio.cdr.decode import needs_rosbags

from .test_rosio_support import BOOL, HUMBLE, JAZZY, ODOM, POINT, POSE, RANGE, TF, odom_msg

INTS = {
    "int8": (-(2**7), 2**7 - 1), "uint8": (0, 2**8 - 1), "byte": (-(2**7), 2**7 - 1),
    "char": (0, 255), "int16": (-(2**15), 2**15 - 1), "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1), "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1), "uint64": (0, 2**64 - 1),
}  # fmt: skip
TEXT = st.text(
    st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=12
)


def primitive(name: str) -> st.SearchStrategy[Any]:
    if name == "bool":
        return st.booleans()
    if name in INTS:
        return st.integers(*INTS[name])
    if name == "float32":
        return st.floats(width=32)
    if name == "float64":
        return st.floats()
    assert name == "string"
    return TEXT


NP = {"bool": np.bool_, "byte": np.int8, "char": np.uint8, "float32": np.float32,
      "float64": np.float64}  # fmt: skip


def value(store: Typestore, desc: Any, depth: int = 0) -> st.SearchStrategy[Any]:
    node, detail = desc
    if node == Nodetype.BASE:
        return primitive(detail[0])
    if node == Nodetype.NAME:
        return message(store, detail, depth + 1)
    sub, n = detail
    size = st.just(n) if node == Nodetype.ARRAY else st.integers(0, 3 if depth < 3 else 0)
    if sub[0] == Nodetype.BASE and sub[1][0] != "string":
        dtype = NP.get(sub[1][0], np.dtype(sub[1][0]))
        return size.flatmap(
            lambda k: st.lists(primitive(sub[1][0]), min_size=k, max_size=k).map(
                lambda xs: np.array(xs, dtype=dtype)
            )
        )
    return size.flatmap(lambda k: st.lists(value(store, sub, depth), min_size=k, max_size=k))


@functools.cache
def message(store: Typestore, typename: str, depth: int = 0) -> st.SearchStrategy[Any]:
    fields = store.fielddefs[typename][1]
    cls = store.types[typename]
    return st.tuples(*(value(store, d, depth) for _, d in fields)).map(lambda args: cls(*args))


def same(a: Any, b: Any) -> bool:
    if isinstance(b, float) or isinstance(a, float | np.floating):
        fa, fb = float(a), float(b)
        return (math.isnan(fa) and math.isnan(fb)) or (
            fa == fb and math.copysign(1, fa) == math.copysign(1, fb)
        )
    if isinstance(b, np.ndarray):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(b, list):
        return repr(a) == repr(b)  # rosbags objects; repr treats NaN == NaN
    return bool(a == b) and type(a) is not np.ndarray


def walk_path(obj: Any, path: str) -> Any:
    for part in path.split("."):
        obj = obj[int(part)] if part.isdigit() else getattr(obj, part)
    return obj


def check_against_rosbags(store: Typestore, msgtype: str, msgs: list[Any], endian: list[bool],
                          fields: list[str], *, fast: bool = True) -> None:  # fmt: skip
    payloads = [bytes(store.serialize_cdr(m, msgtype, little_endian=e)) for m, e in
                zip(msgs, endian, strict=True)]  # fmt: skip
    batch = RawBatch.from_payloads("/t", msgtype, np.arange(len(msgs)), payloads)
    got = decode_fields(batch, store, fields)
    if fast:
        assert not needs_rosbags(batch, store, fields).any(), "valid messages take the fast path"
    oracle = [store.deserialize_cdr(p, msgtype) for p in payloads]
    for name in fields:
        column = got[name]
        assert len(column) == len(msgs)
        for i, want in enumerate(oracle):
            expect = walk_path(want, name)
            assert same(column[i], expect), (name, i, column[i], expect)


TYPES = [
    (HUMBLE, RANGE), (JAZZY, RANGE), (JAZZY, ODOM), (JAZZY, POINT), (JAZZY, POSE), (JAZZY, BOOL),
    (JAZZY, "nav_msgs/msg/OccupancyGrid"), (JAZZY, "sensor_msgs/msg/LaserScan"),
    (JAZZY, "sensor_msgs/msg/Imu"), (HUMBLE, "std_msgs/msg/Empty"),
    (JAZZY, "diagnostic_msgs/msg/DiagnosticArray"), (JAZZY, "sensor_msgs/msg/JointState"),
]  # fmt: skip


@pytest.mark.parametrize(("store", "msgtype"), TYPES, ids=[f"{s is HUMBLE}-{t}" for s, t in TYPES])
@settings(max_examples=12, deadline=None)
@given(data=st.data())
def test_fields_equal_rosbags_for_random_messages(
    store: Typestore, msgtype: str, data: Any
) -> None:
    msgs = data.draw(st.lists(message(store, msgtype), min_size=1, max_size=8))
    endian = data.draw(st.lists(st.booleans(), min_size=len(msgs), max_size=len(msgs)))
    check_against_rosbags(store, msgtype, msgs, endian, leaf_fields(store, msgtype))


@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_tf_messages_sequences_come_from_rosbags(data: Any) -> None:
    msgs = data.draw(st.lists(message(JAZZY, TF), min_size=1, max_size=6))
    check_against_rosbags(JAZZY, TF, msgs, [True] * len(msgs), ["transforms"], fast=False)
    with_one = [m for m in msgs if m.transforms]
    if with_one:
        fields = ["transforms.0.child_frame_id", "transforms.0.transform.translation.x"]
        check_against_rosbags(JAZZY, TF, with_one, [True] * len(with_one), fields, fast=False)


@settings(max_examples=40, deadline=None)
@given(frames=st.lists(TEXT, min_size=1, max_size=30), data=st.data())
def test_frame_ids_of_varying_length_decode_with_the_fields_after_them(
    frames: list[str], data: Any
) -> None:
    ranges = data.draw(st.lists(st.floats(width=32), min_size=len(frames), max_size=len(frames)))
    msgs = [
        JAZZY.types[RANGE](
            JAZZY.types["std_msgs/msg/Header"](JAZZY.types["builtin_interfaces/msg/Time"](i, 0), f),
            0, 0.5, 0.1, 4.0, r, 0.0,
        )
        for i, (f, r) in enumerate(zip(frames, ranges, strict=True))
    ]  # fmt: skip
    check_against_rosbags(JAZZY, RANGE, msgs, [True] * len(msgs), leaf_fields(JAZZY, RANGE))


def test_uniform_batch_gives_plain_numpy_arrays() -> None:
    msgs = [JAZZY.types[BOOL](i % 2 == 0) for i in range(5)]
    payloads = [bytes(JAZZY.serialize_cdr(m, BOOL)) for m in msgs]
    got = decode_fields(RawBatch.from_payloads("/b", BOOL, range(5), payloads), JAZZY, ["data"])
    assert got["data"].dtype == np.bool_
    assert got["data"].tolist() == [True, False, True, False, True]


def test_humble_payload_with_jazzy_schema_is_a_clear_error() -> None:
    humble = HUMBLE.types[RANGE](
        HUMBLE.types["std_msgs/msg/Header"](HUMBLE.types["builtin_interfaces/msg/Time"](1, 2), "s"),
        0, 0.5, 0.1, 4.0, 1.0,
    )  # fmt: skip
    batch = RawBatch.from_payloads("/r", RANGE, [7], [bytes(HUMBLE.serialize_cdr(humble, RANGE))])
    with pytest.raises(LogError, match="does not decode as sensor_msgs/msg/Range"):
        decode_fields(batch, JAZZY, ["range"])


def test_unknown_field_names_the_fields_it_has() -> None:
    batch = RawBatch.from_payloads("/r", RANGE, [], [])
    with pytest.raises(LogError, match=r"has no field 'header\.stamp\.secs'.*sec, nanosec"):
        decode_fields(batch, JAZZY, ["header.stamp.secs"])
    assert decode_fields(batch, JAZZY, ["range"])["range"].shape == (0,)


def test_invalid_utf8_string_is_a_clear_error() -> None:
    msg = JAZZY.types[POINT](
        JAZZY.types["std_msgs/msg/Header"](JAZZY.types["builtin_interfaces/msg/Time"](1, 2), "ab"),
        JAZZY.types["geometry_msgs/msg/Point"](1.0, 2.0, 3.0),
    )
    good = bytes(JAZZY.serialize_cdr(msg, POINT))
    bad = bytearray(good)
    bad[good.index(b"ab")] = 0xFF
    batch = RawBatch.from_payloads("/p", POINT, [1, 2], [good, bytes(bad)])
    with pytest.raises(LogError, match=r"message 1 of /p .* does not decode"):
        decode_fields(batch, JAZZY, ["header.frame_id", "point.x"])
    ok = RawBatch.from_payloads("/p", POINT, [1], [good])
    assert decode_fields(ok, JAZZY, ["header.frame_id"])["header.frame_id"].tolist() == ["ab"]


def test_a_payload_longer_than_its_message_is_a_clear_error() -> None:
    """rosbags 0.11 asserts on the trailing bytes, later versions raise SerdeError: a LogError
    naming the message either way (a random byte flip in a length field found it)."""
    good = bytes(HUMBLE.serialize_cdr(odom_msg(HUMBLE, 10**9, 1.0, 2.0, 0.5), ODOM))
    batch = RawBatch.from_payloads("/odom", ODOM, [1, 2], [good, good + b"\x00" * 64])
    with pytest.raises(LogError, match=r"message 1 of /odom .* does not decode"):
        decode_fields(batch, HUMBLE, ["header.frame_id", "header.stamp.sec"])
