"""The batch MCAP writer's files are standard: mcap (with CRCs), rosbags and sonarcal read them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader

from sonarcal.logs.rosio import open_log
from sonarcal.logs.rosio.mcap.writer import LogWriter


def _write(path: Path) -> list[tuple[str, int, bytes]]:
    written = []
    with path.open("wb") as stream:
        writer = LogWriter(stream, chunk_size=4096)
        writer.metadata("sonarcal", {"seed": "1"})
        a = writer.channel("/a", "std_msgs/msg/Int32")
        b = writer.channel("/b", "std_msgs/msg/String", latched=True)
        store = writer.typestore
        for batch in range(20):
            times = 10**9 + batch * 1000 + np.arange(50, dtype=np.int64) * 10
            channels = np.where(np.arange(50) % 3 == 0, b, a).astype(np.int64)
            payloads = []
            for i, channel in enumerate(channels.tolist()):
                if channel == a:
                    msg = store.types["std_msgs/msg/Int32"](data=batch * 50 + i)
                    payloads.append(writer.serialize(msg, "std_msgs/msg/Int32"))
                else:
                    msg = store.types["std_msgs/msg/String"](data=f"m{batch}-{i}")
                    payloads.append(writer.serialize(msg, "std_msgs/msg/String"))
            writer.write_interleaved(
                channels, times[::-1].copy(), payloads
            )  # reversed: sorted on write
            order = np.argsort(times[::-1], kind="stable")
            written += [
                ("/a" if channels[j] == a else "/b", int(times[::-1][j]), payloads[j])
                for j in order
            ]
            if batch == 10:
                writer.flush()
        writer.finish()
    return written


def test_mcap_reads_it_with_crc_validation(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    written = _write(path)
    with path.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        got = [
            (c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(log_time_order=False)
        ]
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert got == written
    assert summary.statistics.message_count == len(written)
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) > 2
    assert metadata == {"sonarcal": {"seed": "1"}}
    sequences = {}
    with path.open("rb") as stream:
        records = list(StreamReader(stream, validate_crcs=True).records)
    for record in records:
        if type(record).__name__ == "Message":
            assert record.sequence == sequences.get(record.channel_id, 0) + 1
            sequences[record.channel_id] = record.sequence
    assert sum(sequences.values()) == len(written)


def test_rosbags_and_sonarcal_read_it_as_intact(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    written = _write(path)
    with AnyReader([path]) as reader:
        values = [reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages()]
    assert len(values) == len(written)
    with open_log(path) as log:
        assert {t: i.count for t, i in log.topics().items()} == {
            "/a": sum(1 for w in written if w[0] == "/a"),
            "/b": sum(1 for w in written if w[0] == "/b"),
        }
        n = sum(
            len(batch) for window in log.iter_windows(["/a", "/b"]) for batch in window.values()
        )
        assert n == len(written)
        assert not log.damage


def test_concatenated_batches_keep_every_payload_in_log_time_order() -> None:
    from sonarcal.logs.rosio import RawBatch

    first = RawBatch.from_payloads("/a", "std_msgs/msg/Int32", [1, 5, 9], [b"a1", b"a5", b"a9"])
    second = RawBatch.from_payloads("/a", "std_msgs/msg/Int32", [7, 12], [b"b7", b"b12"])
    merged = RawBatch.concat([first, second])
    assert merged.log_time.tolist() == [1, 5, 7, 9, 12]  # a late message sorted into place
    assert merged.payloads() == [b"a1", b"a5", b"b7", b"a9", b"b12"]
    assert RawBatch.concat([first]) is first
