"""simulate: episodes/s and messages/s of ``sonarcal simulate`` against plain serialise + write.

The baseline takes the very messages the simulation wrote, as rosbags message objects built
beforehand, and times serialising each with rosbags and adding it with the plain mcap Writer
(zstd chunks of the same size): what any ROS 2 Python tool pays to write them. The ratio is
sonarcal's messages/s (simulation included) over the baseline's.
"""

from __future__ import annotations

import io
import tempfile
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import Writer
from rosbags.typesys import Stores, get_typestore

from benchmarks._timing import median_seconds
from sonarcal.logs.simlog import write_simulation_log
from sonarcal.sim.config import default_config


def _decoded_messages(path: Path) -> list[tuple[str, str, int, Any]]:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    out = []
    with path.open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            assert schema is not None, "sonarcal writes a schema for every channel"
            msg = typestore.deserialize_cdr(message.data, schema.name)
            out.append((channel.topic, schema.name, message.log_time, msg))
    return out


def _serialise_and_write(messages: list[tuple[str, str, int, Any]]) -> int:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(io.BytesIO())
    writer.start(profile="ros2", library="baseline")
    channels: dict[str, int] = {}
    for topic, msgtype, log_time, msg in messages:
        if topic not in channels:
            text, _ = typestore.generate_msgdef(msgtype, ros_version=2)
            schema = writer.register_schema(name=msgtype, encoding="ros2msg", data=text.encode())
            channels[topic] = writer.register_channel(
                topic=topic,
                message_encoding="cdr",
                schema_id=schema,
                metadata={"offered_qos_profiles": ""},
            )
        data = bytes(typestore.serialize_cdr(msg, msgtype))
        writer.add_message(channels[topic], log_time=log_time, data=data, publish_time=log_time)
    writer.finish()
    return len(messages)


def run(quick: bool = False) -> dict[str, Any]:
    """Measure; returns the ``simulate`` entry of the benchmark JSON."""
    episodes = 300 if quick else 2000
    repeats = 3 if quick else 5
    config = default_config()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.mcap"

        def simulate() -> int:
            return write_simulation_log(
                path, config, episodes=episodes, seed=0, force=True
            ).messages

        seconds, messages = median_seconds(simulate, repeats)
        decoded = _decoded_messages(path)
    base_seconds, base_messages = median_seconds(lambda: _serialise_and_write(decoded), repeats)
    rate = messages / seconds
    base_rate = base_messages / base_seconds
    return {
        "episodes_per_s": episodes / seconds,
        "messages_per_s": rate,
        "baseline": {
            "name": "rosbags serialize_cdr + mcap Writer, same messages",
            "messages_per_s": base_rate,
        },
        "ratio": rate / base_rate,
        "input": {"episodes": episodes, "messages": messages, "repeats": repeats},
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=False), indent=2))
