"""Typestores for a log's topics: from the schema stored in the file, else from a ROS 2 distro.

A file's own schema always wins: Humble and Jazzy ``sensor_msgs/msg/Range`` differ (Jazzy adds
``float32 variance``), and a payload decodes only with the definition it was written with. When a
channel has no usable schema (empty text, encoding ``unknown``, a rosbag2 Humble ``.db3``), the
definitions of a distro are used: the distro the bag names (``ros_distro`` in ``metadata.yaml`` or
the ``.db3``) if rosbags knows it, else Jazzy, unless Jazzy's and Humble's definitions of that type
differ and a sample payload decodes with Humble's but not Jazzy's.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable

from rosbags.interfaces import Nodetype
from rosbags.serde import SerdeError
from rosbags.typesys import (
    Stores,
    TypesysError,
    get_types_from_idl,
    get_types_from_msg,
    get_typestore,
)
from rosbags.typesys.store import Typestore

from ....errors import LogError

FALLBACK_DISTROS = ("ros2_jazzy", "ros2_humble")
DECODE_ERRORS = (
    SerdeError,
    struct.error,
    UnicodeDecodeError,
    KeyError,
    ValueError,
    IndexError,
    AssertionError,
)
"""What rosbags' deserialisers raise on a payload that does not fit (0.11.0 lets struct's and
UTF-8's errors through, and asserts on a payload longer than its message, where later versions
raise ``SerdeError``)."""
_IDL_SEPARATOR = "=" * 80 + "\n"


@functools.cache
def distro_typestore(name: str) -> Typestore:
    """The typestore of ROS 2 distro ``name`` (``ros2_jazzy``, ``humble``…), shared and cached."""
    key = name if name.startswith("ros") else f"ros2_{name}"
    return get_typestore(Stores(key))


def known_distro(name: str | None) -> str | None:
    """``ros2_<name>`` if rosbags has that distro's definitions, else None."""
    if not name:
        return None
    key = name.lower() if name.lower().startswith("ros") else f"ros2_{name.lower()}"
    return key if key in {s.value for s in Stores} and key.startswith("ros2_") else None


@functools.lru_cache(maxsize=256)
def typestore_from_schema(msgtype: str, encoding: str, text: str) -> Typestore:
    """A typestore holding ``msgtype`` and its dependencies as ``text`` defines them.

    Cached by its arguments: logs with the same schemas share typestores (and rosbags' generated
    deserialisers). Treat the result as read-only.

    Raises:
        TypesysError: the text does not parse or does not define ``msgtype``.
    """
    if encoding in ("ros2msg", "ros1msg"):  # rosbags reads both: ROS 1's Header and time too
        types = get_types_from_msg(text, msgtype)
    elif encoding == "ros2idl":
        types = {}
        if text.startswith(f"{_IDL_SEPARATOR}IDL: "):
            for part in text.split(_IDL_SEPARATOR)[1:]:
                _, idl = part.split("\n", 1)
                types.update(get_types_from_idl(idl))
        else:
            types.update(get_types_from_idl(text))
    else:
        raise TypesysError(f"schema encoding {encoding!r} is not ros2msg or ros2idl")
    if msgtype not in types:
        raise TypesysError(f"the schema does not define {msgtype}")
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    missing = undefined_types(store, msgtype)
    if missing:
        raise TypesysError(f"the schema uses types it does not define: {', '.join(missing)}")
    return store


def undefined_types(store: Typestore, msgtype: str) -> list[str]:
    """Types that ``msgtype`` uses, directly or through its fields, that ``store`` lacks."""
    seen: set[str] = set()
    missing: list[str] = []
    todo = [msgtype]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        if name not in store.fielddefs:
            missing.append(name)
            continue
        for _, field_desc in store.fielddefs[name][1]:
            desc = field_desc
            while desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                desc = desc[1][0]
            if desc[0] == Nodetype.NAME:
                todo.append(desc[1])
    return sorted(missing)


def _definition(store: Typestore, msgtype: str) -> str | None:
    if msgtype not in store.fielddefs:
        return None
    text: str = store.generate_msgdef(msgtype, ros_version=2)[0]
    return text


def fits(store: Typestore, msgtype: str, payload: bytes) -> bool:
    """True if ``payload`` decodes as ``msgtype`` of ``store`` using all of its bytes."""
    try:
        store.deserialize_cdr(payload, msgtype)
    except DECODE_ERRORS:
        return False
    return True


def fallback_typestore(
    msgtype: str, *, hint: str | None, sample: Callable[[], bytes | None]
) -> tuple[Typestore, str]:
    """A distro typestore for ``msgtype`` and its name, for a topic without a usable schema.

    Args:
        msgtype: ``pkg/msg/Name``.
        hint: a distro name the log itself gives, if any.
        sample: gives one payload of the topic (called only when the choice depends on it).

    Raises:
        LogError: no distro that rosbags knows defines ``msgtype``.
    """
    distro = known_distro(hint)
    if distro is not None and msgtype in distro_typestore(distro).fielddefs:
        return distro_typestore(distro), distro
    candidates = [d for d in FALLBACK_DISTROS if msgtype in distro_typestore(d).fielddefs]
    if not candidates:
        raise LogError(
            f"the log stores no message definition for {msgtype} and sonarcal does not know it: "
            "record with a rosbag2 that stores schemas (Iron or later) or use an MCAP with schemas"
        )
    texts = {_definition(distro_typestore(d), msgtype) for d in candidates}
    if len(texts) > 1:
        payload = sample()
        if payload is not None:
            for d in candidates:
                if fits(distro_typestore(d), msgtype, payload):
                    return distro_typestore(d), d
    return distro_typestore(candidates[0]), candidates[0]
