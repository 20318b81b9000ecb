"""``sonarcal info``: what a log, samples, model or grids file holds, as one JSON-able dict.

:func:`describe` detects the kind from the file itself (a folder or MCAP/SQLite magic: a log, or a
grids file when it carries ``/sonarcal/…`` occupancy grids; a zip: an ``.npz`` whose ``meta``
names its kind) and returns a summary; it never prints. A log is read whole once, so that damage
anywhere in it is found.
"""

from __future__ import annotations

import datetime as dt
import json
import shlex
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from ..core.ring import Ring
from ..core.samples import FREE, HIT, UNKNOWN, load_samples
from ..errors import InputError
from ..logs.contacts import SUPPORTED as CONTACT_TYPES
from ..logs.decode import decode_ranges
from ..logs.rosio import (
    LOG_SIGNATURES,
    Damage,
    LogFile,
    RawBatch,
    TopicInfo,
    decode_fields,
    open_log,
)
from ..logs.tf import TF_TOLERANCE
from ..logs.topics import (
    BASE_FRAME,
    CONTACT_TOPIC,
    GRID_TYPE,
    GRIDS_PREFIX,
    ODOM_TOPIC,
    ODOM_TYPE,
    RANGE_TOPIC,
    RANGE_TYPE,
    TF_STATIC_TOPIC,
    TF_TOPIC,
)
from ..models.modelfile import load_model
from ..models.training import range_bin_index, range_bins
from .transducers import TransducerTable
from .views import GridTopicSummary, simulator_config

Kind = Literal["log", "grids", "samples", "model"]
ZIP_MAGIC = b"PK\x03\x04"


def detect_kind(path: Path) -> Kind:
    """The kind of file at ``path`` from its content (not its name).

    Raises:
        InputError: it does not exist, or is none of the four kinds.
    """
    path = Path(path)
    if path.is_dir():
        return _log_or_grids(path)
    if not path.is_file():
        raise InputError(f"{path} does not exist")
    with path.open("rb") as stream:
        head = stream.read(16)
    if head.startswith(LOG_SIGNATURES):
        return _log_or_grids(path)
    if head.startswith(ZIP_MAGIC):
        kind = _npz_kind(path)
        if kind in ("samples", "model"):
            return kind  # type: ignore[return-value]
        raise InputError(
            f"{path} is an .npz file but not a sonarcal samples or model file (kind={kind!r})"
        )
    raise InputError(
        f"{path} is not a log, samples, model or grids file (a log is an MCAP, a .db3, a "
        "rosbag2 folder or a ROS 1 .bag)"
    )


def _npz_kind(path: Path) -> str | None:
    try:
        with zipfile.ZipFile(path) as archive, archive.open("meta.npy") as member:
            meta = json.loads(str(np.lib.format.read_array(member, allow_pickle=False)))
    except (KeyError, OSError, ValueError, zipfile.BadZipFile) as err:
        raise InputError(
            f"{path} is an .npz file without a readable sonarcal meta ({err})"
        ) from err
    return meta.get("kind") if isinstance(meta, dict) else None


def _log_or_grids(path: Path) -> Kind:
    with open_log(path) as log:
        return "grids" if _is_grids(log) else "log"


def _is_grids(log: LogFile) -> bool:
    return (
        any(
            t.startswith(GRIDS_PREFIX) and info.msgtype == GRID_TYPE
            for t, info in log.topics().items()
        )
        or log.metadata().get("sonarcal", {}).get("command") == "convert"
    )


def describe(path: Path, *, ring: Ring | None = None) -> dict[str, Any]:
    """A summary of any sonarcal input or output (see ``docs/formats.md`` for the keys);
    ``ring`` places a log's transducer frames that no transform places.

    Raises:
        InputError, LogError: the file is not one of the four kinds, or is unreadable.
    """
    path = Path(path)
    kind = detect_kind(path)
    if kind == "samples":
        return describe_samples(path)
    if kind == "model":
        return describe_model(path)
    return describe_log(path, ring=ring)


# ----------------------------------------------------------------------------- logs


class _RangeTopic:
    """Readings of one Range topic, per sensor frame (decoded at once at the end: cheaper than
    window by window when a window holds one reading)."""

    def __init__(self, topic: str, msgtype: str) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.times: list[NDArray[np.int64]] = []
        self.payloads: list[bytes] = []

    def add(self, batch: RawBatch) -> None:
        self.times.append(batch.log_time)
        self.payloads += batch.payloads()

    def sensors(self, store: Any) -> list[dict[str, Any]]:
        """One entry per ``header.frame_id``: limits, counts of every kind of reading."""
        if not self.payloads:
            return []
        batch = RawBatch.from_payloads(
            self.topic, self.msgtype, np.concatenate(self.times), self.payloads
        )
        r = decode_ranges(batch, store)
        out = []
        for frame in np.unique(r.frame_id).tolist():
            pick = r.frame_id == frame
            s, lo, hi = r.range_m[pick], r.min_range[pick], r.max_range[pick]
            finite = np.isfinite(s)
            valid = finite & (s >= lo) & (s <= hi)
            out.append(
                {
                    "topic": self.topic,
                    "frame_id": frame,
                    "readings": int(s.size),
                    "min_range": _f32(lo[0]),
                    "max_range": _f32(hi[0]),
                    "field_of_view": _f32(r.field_of_view[pick][0]),
                    "valid": int(np.count_nonzero(valid)),
                    "no_echo": int(np.count_nonzero(s == np.inf)),
                    "too_close": int(np.count_nonzero(s == -np.inf)),
                    "nan": int(np.count_nonzero(np.isnan(s))),
                    "outside_limits": int(np.count_nonzero(finite & ~valid)),
                    "range_seen": [_f32(s[finite].min()), _f32(s[finite].max())]
                    if finite.any()
                    else None,
                }
            )
        return out


def _f32(value: float) -> float:
    """A float32 field as the decimal it was written as (0.15, not 0.15000000596)."""
    return float(f"{float(value):.7g}")


def _first_frames(batch: RawBatch, store: Any) -> tuple[str, str]:
    f = decode_fields(batch, store, ["header.frame_id", "child_frame_id"])
    return str(f["header.frame_id"][0]), str(f["child_frame_id"][0])


def _iso(time_ns: int) -> str:
    stamp = dt.datetime.fromtimestamp(time_ns / 1e9, tz=dt.UTC)
    return stamp.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def describe_log(path: Path, *, ring: Ring | None = None) -> dict[str, Any]:
    """Topics, types, counts, duration, sensors, transducers, static frames, maps and damage of
    a log (``ring``: see :class:`~sonarcal.report.transducers.TransducerTable`)."""
    with open_log(path) as log:
        topics = log.topics()
        transducers = TransducerTable(log, ring)
        grids = _is_grids(log)
        ranges = {
            t: _RangeTopic(t, i.msgtype) for t, i in topics.items() if i.msgtype == RANGE_TYPE
        }
        maps = {t: GridTopicSummary(t) for t, i in topics.items() if i.msgtype == GRID_TYPE}
        odometry: dict[str, tuple[str, str]] = {}
        statics: dict[str, dict[str, Any]] = {}
        on_tf: dict[str, dict[str, Any] | None] = {}  # None: it changed
        readable = [t for t, i in topics.items() if i.message_encoding == "cdr"]
        for window in log.iter_windows(readable):
            for topic, batch in window.items():
                if topic in transducers.sources:
                    transducers.add(batch)
                if topic in ranges:
                    ranges[topic].add(batch)
                elif topic in maps:
                    maps[topic].add(batch, log.typestore_for(topic))
                elif topics[topic].msgtype == ODOM_TYPE and topic not in odometry:
                    odometry[topic] = _first_frames(batch, log.typestore_for(topic))
                elif topic == TF_STATIC_TOPIC:
                    decode = log.decoder(topic)
                    messages = [decode(p) for p in batch.payloads()]
                    _add_static(statics, messages)
                    transducers.add_transforms(messages, on_tf=False)
                elif topic == TF_TOPIC:
                    decode = log.decoder(topic)
                    messages = [decode(p) for p in batch.payloads()]
                    _add_tf(on_tf, messages)
                    transducers.add_transforms(messages, on_tf=True)
        body = next(iter(odometry.values()), ("", BASE_FRAME))[1].lstrip("/") or BASE_FRAME
        span = log.time_range()
        duration = 0.0 if span is None else (span[1] - span[0]) / 1e9
        info: dict[str, Any] = {
            "kind": "grids" if grids else "log",
            "path": str(path),
            "files": [str(p) for p in log.parts],
            "size_bytes": log.size_bytes,
            "start": None if span is None else _iso(span[0]),
            "duration_s": duration,
            "topics": _topic_entries(topics, duration),
            "sensors": [e for t, r in ranges.items() for e in r.sensors(log.typestore_for(t))],
            "transducers": transducers.entries(body),
            "empty_ring_messages": transducers.empty_messages(),
            "odometry": [
                {"topic": t, "frame_id": f[0], "child_frame_id": f[1], "count": topics[t].count}
                for t, f in odometry.items()
            ],
            "contacts": [
                {"topic": t, "type": i.msgtype, "count": i.count}
                for t, i in topics.items()
                if i.msgtype in CONTACT_TYPES
            ],
            "tf_static": [statics[child] for child in sorted(statics)],
            "tf_constant": [e for _, e in sorted(on_tf.items()) if e is not None],
            "maps": [_map_entry(m.result(log)) for m in maps.values()],
            "simulated": _simulated(log.metadata()),
            "damage": _damage_entry(log.damage),
            "late_messages": log.late_messages,
            "notices": list(log.notices),
        }
    info["extract_command"] = _extract_command(path, info)
    return info


def _topic_entries(topics: Mapping[str, TopicInfo], duration_s: float) -> list[dict[str, Any]]:
    """Each topic's type, message count and mean rate (Hz; None without messages or duration)."""
    return [
        {
            "topic": t,
            "type": i.msgtype,
            "count": i.count,
            "rate_hz": None if not i.count or duration_s <= 0 else round(i.count / duration_s, 3),
        }
        for t, i in topics.items()
    ]


def _damage_entry(damage: Damage) -> dict[str, Any]:
    """What the reader lost to damage, as ``info --json`` reports it."""
    return {
        "found": bool(damage),
        "chunks_lost": damage.chunks_lost,
        "messages_lost": damage.messages_lost,
        "messages_lost_by_topic": dict(damage.messages_lost_by_topic),
        "bytes_unread": damage.bytes_unread,
        "notes": list(damage.notes),
    }


def _transform_entry(tf: Any) -> dict[str, Any]:
    """A ``geometry_msgs/msg/TransformStamped`` as parent, child, x, y, z (m) and yaw (rad)."""
    t, q = tf.transform.translation, tf.transform.rotation
    return {
        "parent": tf.header.frame_id.lstrip("/"),
        "child": tf.child_frame_id.lstrip("/"),
        "x": float(t.x),
        "y": float(t.y),
        "z": float(t.z),
        "yaw": float(se2.yaw_from_quaternion(q.x, q.y, q.z, q.w)),
    }


def _add_static(statics: dict[str, dict[str, Any]], messages: list[Any]) -> None:
    """Every transform of ``tf2_msgs/msg/TFMessage`` messages, by child frame (latest wins)."""
    for message in messages:
        for tf in message.transforms:
            statics[tf.child_frame_id.lstrip("/")] = _transform_entry(tf)


def _add_tf(on_tf: dict[str, dict[str, Any] | None], messages: list[Any]) -> None:
    """``/tf`` transforms by child frame: the first value while every later one equals it (a
    constant transform, static for sonarcal), None once one differs."""
    for message in messages:
        for tf in message.transforms:
            entry = _transform_entry(tf)
            first = on_tf.setdefault(entry["child"], entry)
            if first is not None and not _same_transform(first, entry):
                on_tf[entry["child"]] = None


def _same_transform(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Same parent, and x, y, yaw within :data:`~sonarcal.logs.tf.TF_TOLERANCE`."""
    delta = [a[k] - b[k] for k in ("x", "y")] + [float(se2.wrap_angle(a["yaw"] - b["yaw"]))]
    return bool(a["parent"] == b["parent"] and max(map(abs, delta)) <= TF_TOLERANCE)


def _map_entry(grid: Any) -> dict[str, Any]:
    return {
        "topic": grid.topic,
        "count": grid.count,
        "frames": list(grid.frames),
        "resolutions": list(grid.resolutions),
        "largest": {"width": grid.largest[0], "height": grid.largest[1]},
        "last": None if grid.last is None else grid.last.stats(),
    }


def _simulated(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, Any] | None:
    record = metadata.get("sonarcal")
    if not record:
        return None
    out: dict[str, Any] = {k: v for k, v in record.items() if k != "config"}
    for key in ("episodes", "seed"):
        if key in out and out[key].isdigit():
            out[key] = int(out[key])
    _, why = simulator_config(record)
    if why is not None:
        out["config_error"] = (
            "the simulator config stored in the log's 'sonarcal' metadata is not a JSON "
            f"object ({why}); plot --log uses the default speed and odometry rate instead"
        )
    return out


def _extract_command(path: Path, info: Mapping[str, Any]) -> str | None:
    """The ``sonarcal extract`` command for this log, when its topics make one clear."""
    if info["kind"] != "log" or not info["sensors"] or not info["odometry"]:
        return None
    args = ["sonarcal", "extract", str(path), "-o", "samples.npz"]
    range_topic = info["sensors"][0]["topic"]
    odom_topic = info["odometry"][0]["topic"]
    if range_topic != RANGE_TOPIC:
        args += ["--range-topic", range_topic]
    if odom_topic != ODOM_TOPIC:
        args += ["--odom-topic", odom_topic]
    contacts = info["contacts"]
    if not contacts:
        return None
    if contacts[0]["topic"] != CONTACT_TOPIC:
        args += ["--contact-topic", contacts[0]["topic"]]
    return shlex.join(args)


# ------------------------------------------------------------------ samples, models


def describe_samples(path: Path) -> dict[str, Any]:
    """Counts and label statistics of a samples file."""
    samples = load_samples(path)
    labels = samples.labels
    s = samples.ranges.astype(np.float64)
    finite = s[np.isfinite(s)]
    free = labels == FREE
    hit = labels == HIT
    labelled = labels != UNKNOWN
    per_sample = labelled.reshape(len(samples), -1).sum(axis=1)
    n_free, n_hit = int(free.sum()), int(hit.sum())
    groups = range_bin_index(s, samples.sensor)
    bins = []
    for k, b in enumerate(range_bins(samples.sensor)):
        pick = groups == k
        bins.append(
            {
                "range": b["range"],
                "samples": int(pick.sum()),
                "free": int(free[pick].sum()),
                "hit": int(hit[pick].sum()),
            }
        )
    meta = samples.meta
    return {
        "kind": "samples",
        "path": str(path),
        "format_version": meta.get("format_version"),
        "sonarcal_version": meta.get("sonarcal_version"),
        "samples": len(samples),
        "grid": samples.grid.to_json(),
        "sensor": samples.sensor.to_json(),
        "labels": {
            "free": n_free,
            "hit": n_hit,
            "unknown": int(labels.size - n_free - n_hit),
            "labelled_fraction": float(labelled.mean()) if labels.size else 0.0,
            "hit_fraction_of_labelled": n_hit / max(n_free + n_hit, 1),
            "per_sample_mean": float(per_sample.mean()) if len(samples) else 0.0,
            "per_sample_max": int(per_sample.max()) if len(samples) else 0,
        },
        "samples_with_hit": int(hit.reshape(len(samples), -1).any(axis=1).sum()),
        "no_echo": int(np.count_nonzero(s == np.inf)),
        "too_close": int(np.count_nonzero(s == -np.inf)),
        "ranges_m": None
        if finite.size == 0
        else {
            "min": float(finite.min()),
            "median": float(np.median(finite)),
            "max": float(finite.max()),
        },
        "time_span_s": float(samples.stamps.max() - samples.stamps.min()) if len(samples) else 0.0,
        "per_range_bin": bins,
        "sources": meta.get("sources", []),
        "options": meta.get("options", {}),
        "damage": meta.get("damage"),
    }


def describe_model(path: Path) -> dict[str, Any]:
    """Hyper-parameters, training data and scores of a model file."""
    model = load_model(path)
    meta = model.meta
    net = meta.get("network", {})
    return {
        "kind": "model",
        "path": str(path),
        "format_version": meta.get("format_version"),
        "sonarcal_version": meta.get("sonarcal_version"),
        "grid": model.grid.to_json(),
        "sensor": model.sensor.to_json(),
        "hyper_parameters": net.get("hyper_parameters", {}),
        "ridge": net.get("ridge"),
        "steps": net.get("steps"),
        "training_data": {
            "samples": meta.get("n_samples"),
            "labelled_cells": meta.get("n_labels"),
            "training_samples": net.get("n_train"),
            "validation_samples": net.get("n_validation"),
            "test_samples": meta.get("n_test"),
            "samples_sha256": meta.get("samples_sha256"),
            "seed": meta.get("seed"),
        },
        "transducers": meta.get("transducers", []),
        "scores": meta.get("scores", {}),
        "baselines": meta.get("baselines", {}),
        "adaptation": meta.get("adaptation"),
    }
