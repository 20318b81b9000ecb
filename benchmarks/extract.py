"""extract: messages/s of ``sonarcal extract`` against the library path a user would write.

The input is a simulated log (``sonarcal simulate`` defaults). The baseline, like for like: the
mcap library iterating **the same topics** extract reads (range, odometry, contacts,
``/tf_static``: ``make_reader(f).iter_messages(topics=…, log_time_order=False)``) and rosbags
decoding each message (``typestore.deserialize_cdr``), which yields every field extract needs and
more; no segmentation or labelling. sonarcal's figure includes reading, decoding, segmentation
and labelling (not writing the npz). Both rates count the messages of those topics (the messages
read); ratio = sonarcal's rate over the baseline's. ``walk_every_message`` is the bare walk of the
whole file, decoding nothing, for scale.

``container`` keeps the hand-written MCAP reader honest (issue 15): sonarcal's reader alone
(``open_log(…).iter_windows`` of the same topics, every message located and its CDR bytes in
hand, nothing decoded) against the mcap library's ``iter_messages`` of the same topics; ratio =
the library's time over sonarcal's.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from benchmarks._timing import median_seconds
from sonarcal.core.ring import pioneer3dx_front
from sonarcal.labels.extract import ExtractOptions, extract_samples
from sonarcal.logs.rosio import open_log
from sonarcal.logs.simlog import write_simulation_log
from sonarcal.logs.topics import (
    CONTACT_TOPIC,
    ODOM_TOPIC,
    RANGE_TOPIC,
    RING_RANGE_GLOB,
    TF_STATIC_TOPIC,
    ring_range_topic,
)
from sonarcal.sim.config import default_config

READ_TOPICS = (RANGE_TOPIC, ODOM_TOPIC, CONTACT_TOPIC, TF_STATIC_TOPIC)
"""What extract reads of a simulated log (its default topics)."""


def _iterate(path: Path) -> int:
    with path.open("rb") as stream:
        return sum(1 for _ in make_reader(stream).iter_messages(log_time_order=False))


def _iterate_and_decode(path: Path, topics: tuple[str, ...] = READ_TOPICS) -> int:
    """The user's path: mcap over extract's ``topics``, rosbags decoding every message with the
    definitions the file stores (``ros2msg`` schemas)."""
    store = get_typestore(Stores.EMPTY)
    count = 0
    with path.open("rb") as stream:
        reader = make_reader(stream)
        for schema in reader.get_summary().schemas.values():  # type: ignore[union-attr]
            store.register(get_types_from_msg(schema.data.decode(), schema.name))
        for schema, _, message in reader.iter_messages(topics=list(topics), log_time_order=False):
            assert schema is not None  # every channel of a ros2 log has a schema
            store.deserialize_cdr(message.data, schema.name)
            count += 1
    return count


def _iterate_topics(path: Path) -> int:
    """The mcap library's seeking reader over extract's topics, each message's bytes in hand."""
    with path.open("rb") as stream:
        messages = make_reader(stream).iter_messages(topics=list(READ_TOPICS), log_time_order=False)
        return sum(1 for _ in messages)


def _read_windows(path: Path) -> int:
    """sonarcal's reader over extract's topics: raw batches, nothing decoded."""
    with open_log(path) as log:
        return sum(len(b) for w in log.iter_windows(READ_TOPICS) for b in w.values())


_PEAK_RSS = """
import sys
from pathlib import Path
from benchmarks._timing import peak_rss_mb
from sonarcal.labels.extract import ExtractOptions, extract_samples
extract_samples([Path(sys.argv[1])], ExtractOptions())
print(peak_rss_mb())
"""


def _peak_rss_mb(path: Path) -> float:
    """Peak RSS extracting ``path`` in a fresh process, MiB."""
    child = subprocess.run(
        [sys.executable, "-c", _PEAK_RSS, str(path)], capture_output=True, text=True, check=True
    )
    return float(child.stdout.split()[-1])


def memory(folder: Path, episodes: int) -> dict[str, Any]:
    """Streaming check: peak RSS on a log 4× larger stays within 1.5× (target)."""
    small, large = folder / "small.mcap", folder / "large.mcap"
    write_simulation_log(small, default_config(), episodes=episodes, seed=1)
    write_simulation_log(large, default_config(), episodes=4 * episodes, seed=1)
    small_mb, large_mb = _peak_rss_mb(small), _peak_rss_mb(large)
    return {
        "episodes": [episodes, 4 * episodes],
        "bytes": [small.stat().st_size, large.stat().st_size],
        "peak_rss_mb": [small_mb, large_mb],
        "ratio": large_mb / small_mb,
    }


def run(quick: bool = False) -> dict[str, Any]:
    """Measure; returns the ``extract`` entry of the benchmark JSON."""
    episodes = 300 if quick else 1000
    repeats = 3 if quick else 5
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.mcap"
        messages = write_simulation_log(path, default_config(), episodes=episodes, seed=0).messages
        walk_seconds, counted = median_seconds(lambda: _iterate(path), repeats)
        base_seconds, read = median_seconds(lambda: _iterate_and_decode(path), repeats)
        seconds, result = median_seconds(lambda: extract_samples([path], ExtractOptions()), repeats)
        library_s, library_read = median_seconds(lambda: _iterate_topics(path), repeats)
        reader_s, reader_read = median_seconds(lambda: _read_windows(path), repeats)
        size = path.stat().st_size
        rss = memory(Path(folder), 250 if quick else 1000)
        ring = ring_log(Path(folder) / "ring.mcap", episodes // 4, repeats)
    assert counted == messages
    assert library_read == reader_read == read
    return {
        "messages_per_s": read / seconds,
        "samples_per_s": len(result.samples) / seconds,
        "baseline": {
            "name": "mcap iter_messages of the same topics + rosbags deserialize_cdr of each",
            "messages_per_s": read / base_seconds,
        },
        "ratio": base_seconds / seconds,
        "walk_every_message": {
            "name": "mcap iter_messages(log_time_order=False) of every message, no decoding",
            "messages_per_s": messages / walk_seconds,
        },
        "container": {
            "name": "sonarcal's MCAP reader alone (raw batches of the same topics)",
            "messages_per_s": read / reader_s,
            "baseline": {
                "name": "mcap iter_messages of the same topics, no decoding",
                "messages_per_s": read / library_s,
            },
            "ratio": library_s / reader_s,
        },
        "input": {
            "episodes": episodes,
            "messages": messages,
            "messages_read": read,
            "topics": list(READ_TOPICS),
            "bytes": size,
            "repeats": repeats,
        },
        "memory": rss,
        "ring": {
            **ring,
            "samples_ratio_to_single": ring["samples_per_s"] * seconds / len(result.samples),
        },
    }


def ring_log(path: Path, episodes: int, repeats: int) -> dict[str, Any]:
    """extract of a simulated ``pioneer3dx-front`` ring (8 Range topics, 8 samples per episode)
    against the same baseline over its topics."""
    ring = pioneer3dx_front()
    write_simulation_log(path, default_config(), episodes=episodes, seed=0, ring=ring)
    topics = (*(ring_range_topic(int(i)) for i in ring.ids), *READ_TOPICS[1:])
    options = ExtractOptions(range_topic=RING_RANGE_GLOB)
    base_seconds, read = median_seconds(lambda: _iterate_and_decode(path, topics), repeats)
    seconds, result = median_seconds(lambda: extract_samples([path], options), repeats)
    return {
        "name": "the same drive's episodes ranged by pioneer3dx-front (8 topics)",
        "episodes": episodes,
        "samples_per_s": len(result.samples) / seconds,
        "messages_per_s": read / seconds,
        "baseline_messages_per_s": read / base_seconds,
        "ratio": base_seconds / seconds,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=False), indent=2))
