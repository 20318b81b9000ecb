"""Damaged logs: truncations, flipped bytes, broken summaries, out-of-order chunks.

The oracle is ``mcap``'s own reading of the intact file (which messages sit in which chunk, where
each chunk ends): a damaged copy must yield exactly the messages of the chunks it still holds whole.
"""

from __future__ import annotations

import io
import struct
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from sonarcal.errors import LogError
from sonarcal.logs.rosio import decode_fields, open_log, require_topics

from .test_rosio_support import (
    JAZZY,
    ODOM,
    TF,
    ChunkFacts,
    Msg,
    chunk_facts,
    odom_msg,
    read_all,
    robot_messages,
    tf_msg,
    write_bag,
    write_mcap,
    write_split_bag,
)

Facts = tuple[bytes, list[ChunkFacts]]


@pytest.fixture(scope="module")
def intact(tmp_path_factory: pytest.TempPathFactory) -> Facts:
    path = write_mcap(
        tmp_path_factory.mktemp("intact") / "log.mcap",
        robot_messages(JAZZY, readings=40),
        JAZZY,
        chunk_size=2048,
    )
    return path.read_bytes(), chunk_facts(path)


def complete_before(facts: list[ChunkFacts], cut: int) -> Counter:
    return Counter(m for c in facts if c.end <= cut for m in c.messages)


def write(tmp: Path, data: bytes, name: str = "cut.mcap") -> Path:
    path = tmp / name
    path.write_bytes(data)
    return path


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(fraction=st.floats(0.0, 1.0, exclude_max=True))
def test_truncated_file_yields_exactly_its_complete_chunks(
    intact: Facts, tmp_path: Path, fraction: float
) -> None:
    data, facts = intact
    cut = 1 + int(fraction * (len(data) - 1))
    got = Counter(read_all(write(tmp_path, data[:cut])))
    whole = Counter(m for c in facts for m in c.messages)
    assert got == complete_before(facts, cut)
    assert not got - whole  # never more than the intact file
    with open_log(tmp_path / "cut.mcap") as log:
        list(log.iter_windows(list(log.topics())))
        assert log.damage, "a truncated file always says so"


@pytest.mark.parametrize(
    ("where", "words"),
    [
        ("header", "its MCAP header is cut off or damaged (the file has 12 bytes)"),
        ("chunk", "inside a chunk (which starts at byte"),
        ("after last chunk", "after its last complete record, without a summary"),
        ("summary", "its summary or footer is missing or damaged"),
        ("footer", "its summary or footer is missing or damaged"),
    ],
)
def test_truncation_points_and_their_notes(
    intact: Facts, tmp_path: Path, where: str, words: str
) -> None:
    data, facts = intact
    last = facts[-1]
    data_end = data.index(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00", last.end)  # DataEnd record
    cut = {
        "header": 12,
        "chunk": (facts[3].start + facts[3].end) // 2,
        "after last chunk": data_end,
        "summary": data_end + 13 + 40,
        "footer": len(data) - 8 - 10,
    }[where]
    path = write(tmp_path, data[:cut])
    got = Counter(read_all(path))
    assert got == complete_before(facts, cut)
    with open_log(path) as log:
        list(log.iter_windows(list(log.topics())))
        damage = log.damage
    assert any(words in note for note in damage.notes), damage.notes
    assert all(note.startswith("cut.mcap: ") for note in damage.notes)
    if where == "chunk":
        assert damage.chunks_lost == 1
        assert damage.messages_lost is None
        assert damage.bytes_unread == cut - facts[3].start
        assert f"file ends at byte {cut:,} inside a chunk" in damage.notes[0]
        assert "the last 1 chunk(s) were lost" in damage.notes[0]
    else:
        assert damage.chunks_lost == 0


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_flipped_byte_in_a_chunk_skips_that_chunk_only(tmp_path: Path, compression: str) -> None:
    path = write_mcap(
        tmp_path / "log.mcap", robot_messages(JAZZY, readings=30), JAZZY,
        compression=compression, chunk_size=2048,
    )  # fmt: skip
    facts = chunk_facts(path)
    bad = facts[2]
    data = bytearray(path.read_bytes())
    data[(bad.data_offset + bad.end) // 2] ^= 0x5A
    broken = write(tmp_path, bytes(data), "flip.mcap")
    got = Counter(read_all(broken))
    assert got == Counter(m for c in facts if c is not bad for m in c.messages)
    with open_log(broken) as log:
        list(log.iter_windows(list(log.topics())))
        damage = log.damage
    assert damage.chunks_lost == 1
    assert damage.messages_lost == len(bad.messages)
    assert dict(damage.messages_lost_by_topic) == dict(Counter(t for t, _, _ in bad.messages))
    assert f"the chunk at byte {bad.start:,}" in damage.notes[0]
    assert f"({len(bad.messages):,} messages lost)" in damage.notes[0]


def test_flipped_byte_in_the_summary_falls_back_to_scanning(intact: Facts, tmp_path: Path) -> None:
    data, facts = intact
    broken = bytearray(data)
    broken[len(data) - 8 - 29 - 30] ^= 0xFF  # inside the summary offsets, under the summary CRC
    path = write(tmp_path, bytes(broken))
    assert Counter(read_all(path)) == Counter(m for c in facts for m in c.messages)
    with open_log(path) as log:
        assert "summary failed its CRC check" in log.damage.notes[0]
        assert not log.damage.data_lost


def test_truncated_and_corrupt_chunk_together(intact: Facts, tmp_path: Path) -> None:
    data, facts = intact
    cut = (facts[-2].start + facts[-2].end) // 2
    bad = facts[len(facts) // 2]  # all channels are defined before it
    broken = bytearray(data[:cut])
    broken[(bad.data_offset + bad.end) // 2] ^= 0x01
    path = write(tmp_path, bytes(broken))
    want = Counter(m for c in facts if c.end <= cut and c is not bad for m in c.messages)
    assert Counter(read_all(path)) == want
    with open_log(path) as log:
        list(log.iter_windows(list(log.topics())))
        assert log.damage.chunks_lost == 2
        assert log.damage.messages_lost is None  # the cut-off chunk's count is unknown
        topics = log.topics()  # a damaged file's topics come from a scan of its complete chunks
    assert topics["/odom"].count == sum(t == "/odom" for t, _, _ in want.elements())


def test_lost_chunk_with_channel_definitions_counts_the_orphans(
    intact: Facts, tmp_path: Path
) -> None:
    data, facts = intact
    broken = bytearray(data[: len(data) - 20])  # no footer: channels only inside chunks
    broken[(facts[0].data_offset + facts[0].end) // 2] ^= 0x01
    path = write(tmp_path, bytes(broken))
    got = read_all(path)
    with open_log(path) as log:
        list(log.iter_windows(list(log.topics())))
        damage = log.damage
    later = sum(len(c.messages) for c in facts[1:])
    orphans = sum(n for t, n in damage.messages_lost_by_topic.items() if t.startswith("(channel"))
    assert len(got) + orphans == later
    assert damage.messages_lost == len(facts[0].messages) + orphans
    assert any("whose definition was lost with an earlier chunk" in n for n in damage.notes)


def _out_of_order(tmp_path: Path) -> tuple[Path, int]:
    def block(t0: int) -> list[Msg]:
        return [Msg("/odom", "nav_msgs/msg/Odometry", t0 + i, odom_msg(JAZZY, t0 + i, i, 0, 0))
                for i in range(10)]  # fmt: skip

    # chunks in file order: [100, 110), [200, 210), then [0, 10): older than what came before
    messages = block(100) + block(200) + block(0)
    return write_mcap(tmp_path / "ooo.mcap", messages, JAZZY, chunk_size=10**9, flush_every=10), 10


def test_out_of_order_chunks_are_sorted_through_the_index(tmp_path: Path) -> None:
    path, _ = _out_of_order(tmp_path)
    got = read_all(path)
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
    with open_log(path) as log:
        list(log.iter_windows(["/odom"]))
        assert log.late_messages == 0


def test_out_of_order_chunks_without_index_are_counted_late(tmp_path: Path) -> None:
    path, n_old = _out_of_order(tmp_path)
    data = path.read_bytes()
    cut = write(tmp_path, data[: len(data) - 20])  # the footer is gone: read by scanning
    got = read_all(cut)
    assert len(got) == 30
    with open_log(cut) as log:
        windows = list(log.iter_windows(["/odom"]))
        assert log.late_messages == n_old
    assert all(list(w["/odom"].log_time) == sorted(w["/odom"].log_time) for w in windows)


def test_split_bag_with_a_truncated_last_file(tmp_path: Path) -> None:
    first = robot_messages(JAZZY, readings=10)
    second = robot_messages(JAZZY, readings=500, t0=10**10)  # over rosbags' 1 MiB chunks
    folder = write_split_bag(tmp_path / "bag", [first, second], JAZZY, tmp_path)
    last = folder / "bag_1.mcap"
    facts = chunk_facts(last)
    assert len(facts) >= 2
    data = last.read_bytes()
    cut = facts[-1].start + 100
    last.write_bytes(data[:cut])
    got = Counter(read_all(folder))
    n_first = len(first)
    assert sum(got.values()) == n_first + sum(len(c.messages) for c in facts if c.end <= cut)
    with open_log(folder) as log:
        list(log.iter_windows(list(log.topics())))
        assert log.damage.notes[0].startswith("bag_1.mcap: file ends at byte")


def test_flipped_byte_in_a_chunk_header_skips_that_chunk(intact: Facts, tmp_path: Path) -> None:
    data, facts = intact
    broken = bytearray(data)
    bad = facts[4]
    broken[bad.start + 9 + 16] ^= 0x01  # the chunk's uncompressed size, not under any CRC
    path = write(tmp_path, bytes(broken))
    assert Counter(read_all(path)) == Counter(m for c in facts if c is not bad for m in c.messages)
    with open_log(path) as log:
        list(log.iter_windows(list(log.topics())))
        assert log.damage.chunks_lost == 1
        assert "chunk index disagrees with the chunks: read by scanning" in log.damage.notes[0]
        assert f"the chunk at byte {bad.start:,} decompressed to" in log.damage.notes[1]


def test_summary_without_channels_is_completed_by_a_scan(tmp_path: Path) -> None:
    messages = robot_messages(JAZZY, readings=10)
    path = tmp_path / "nochan.mcap"
    with path.open("wb") as f:
        writer = Writer(f, chunk_size=2048, repeat_channels=False, repeat_schemas=False)
        writer.start("ros2", "tests")
        channels: dict[str, int] = {}
        for m in messages:
            if m.topic not in channels:
                text = JAZZY.generate_msgdef(m.msgtype, ros_version=2)[0].encode()
                sid = writer.register_schema(m.msgtype, "ros2msg", text)
                channels[m.topic] = writer.register_channel(m.topic, "cdr", sid, {})
            data = bytes(JAZZY.serialize_cdr(m.obj, m.msgtype))
            writer.add_message(channels[m.topic], m.log_time, data, m.log_time)
        writer.finish()
    assert len(read_all(path)) == len(messages)
    with open_log(path) as log:
        assert log.topics()["/odom"].count == 50
        assert not log.damage


def test_truncated_db3_is_a_clear_error(tmp_path: Path) -> None:
    folder = write_bag(
        tmp_path / "bag", robot_messages(JAZZY, readings=50), JAZZY, storage="sqlite3"
    )
    db = next(folder.glob("*.db3"))
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    with pytest.raises(LogError, match=r"bag\.db3 is not a readable rosbag2 sqlite3 file"):
        open_log(folder)


def test_overlapping_chunks_of_an_intact_file_never_give_late_messages(tmp_path: Path) -> None:
    def chunk(t_other: int, t_odom: int, n: int) -> list[Msg]:
        other = Msg("/tf", TF, t_other, tf_msg(JAZZY, t_other, "odom", "base_link", 0.0))
        return [other] + [
            Msg("/odom", ODOM, t_odom + i, odom_msg(JAZZY, t_odom + i, i, 0, 0)) for i in range(n)
        ]

    # chunk starts 0, 10, 20 (because of /tf) while /odom jumps 100.., 200.., back to 105..
    messages = chunk(0, 100, 10) + chunk(10, 200, 10) + chunk(20, 105, 4)
    path = write_mcap(tmp_path / "lap.mcap", messages, JAZZY, chunk_size=10**9, flush_every=11)
    assert len(chunk_facts(path)) == 3
    with open_log(path) as log:
        times = [t for w in log.iter_windows(["/odom"]) for t in w["/odom"].log_time.tolist()]
        assert log.late_messages == 0
    assert times == sorted(m.log_time for m in messages if m.topic == "/odom")


@pytest.fixture(scope="module")
def crcless(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """Files without chunk CRCs (rosbags' writer, unchunked): damage shows only in structure."""
    tmp = tmp_path_factory.mktemp("crcless")
    bag = write_bag(tmp / "bag", robot_messages(JAZZY, readings=20), JAZZY)
    flat = write_mcap(tmp / "flat.mcap", robot_messages(JAZZY, readings=8), JAZZY, chunked=False)
    return {"rosbags": next(bag.glob("*.mcap")).read_bytes(), "flat": flat.read_bytes()}


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(which=st.sampled_from(["rosbags", "flat"]), spots=st.lists(st.floats(0, 1), min_size=1,
       max_size=3), bits=st.integers(0, 7))  # fmt: skip
def test_random_byte_flips_give_data_or_a_clear_error(
    crcless: dict[str, bytes], tmp_path: Path, which: str, spots: list[float], bits: int
) -> None:
    data = bytearray(crcless[which])
    for spot in spots:
        data[min(int(spot * len(data)), len(data) - 1)] ^= 1 << bits
    path = write(tmp_path, bytes(data))
    error = ""
    try:
        with open_log(path) as log:
            for topic in set(log.topics()) & {"/odom", "/sonar/range"}:
                store = log.typestore_for(topic)
                for window in log.iter_windows([topic]):
                    decode_fields(window[topic], store, ["header.frame_id", "header.stamp.sec"])
            assert isinstance(log.damage.notes, tuple)
    except LogError as err:  # the only exception allowed, and a one-line one
        error = str(err)
    assert "\n" not in error


def stream_reader_messages(data: bytes, topics: dict[int, str]) -> Counter:
    """What mcap's linear StreamReader yields from ``data`` before it stops (the oracle)."""
    got: Counter = Counter()
    try:
        for record in StreamReader(io.BytesIO(data)).records:
            if isinstance(record, McapMessage):
                got[(topics[record.channel_id], record.log_time, record.data)] += 1
    except (McapError, struct.error):
        pass
    return got


@pytest.fixture(scope="module")
def unchunked(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, dict[int, str]]:
    path = tmp_path_factory.mktemp("flat") / "flat.mcap"
    write_mcap(path, robot_messages(JAZZY, readings=15), JAZZY, chunked=False)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return path.read_bytes(), {cid: ch.topic for cid, ch in summary.channels.items()}


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(fraction=st.floats(0.0, 1.0, exclude_max=True))
def test_truncated_unchunked_file_yields_every_complete_message(
    unchunked: tuple[bytes, dict[int, str]], tmp_path: Path, fraction: float
) -> None:
    data, topics = unchunked
    cut = 1 + int(fraction * (len(data) - 1))
    got = Counter(read_all(write(tmp_path, data[:cut])))
    assert got == stream_reader_messages(data[:cut], topics)


def test_late_file_of_a_bag_counts_late_messages(tmp_path: Path) -> None:
    early = robot_messages(JAZZY, readings=5, t0=10**9)
    late = robot_messages(JAZZY, readings=5, t0=10**10)
    folder = write_split_bag(tmp_path / "bag", [late, early], JAZZY, tmp_path)  # listed late first
    with open_log(folder) as log:
        n = sum(len(w["/odom"]) for w in log.iter_windows(["/odom"]))
        assert n == 50
        assert log.late_messages == 25


def test_zero_filled_tail_after_a_crash(intact: Facts, tmp_path: Path) -> None:
    data, facts = intact
    cut = (facts[5].start + facts[5].end) // 2
    path = write(tmp_path, data[:cut] + bytes(len(data) - cut))  # size kept, blocks never written
    assert Counter(read_all(path)) == complete_before(facts, facts[5].start)
    with open_log(path) as log:
        list(log.iter_windows(list(log.topics())))
        damage = log.damage
    assert damage.chunks_lost == 1  # the chunk the zeros cut into
    assert damage.data_lost
    assert any("never reached the disk" in n or "the chunk at byte" in n for n in damage.notes)


def test_damaged_chunk_header_in_a_file_without_summary_is_skipped(
    intact: Facts, tmp_path: Path
) -> None:
    data, facts = intact
    broken = bytearray(data[: len(data) - 20])  # no footer: read by scanning
    bad = facts[len(facts) // 2]  # all channels are defined before it
    after = facts[len(facts) // 2 + 1]
    broken[bad.start + 8] ^= 0x40  # the top byte of its record length: runs past the end
    path = write(tmp_path, bytes(broken))
    assert Counter(read_all(path)) == Counter(m for c in facts if c is not bad for m in c.messages)
    with open_log(path) as log:
        list(log.iter_windows(list(log.topics())))
        damage = log.damage
    assert damage.chunks_lost == 1
    assert f"bytes {bad.start:,}–{after.start:,} do not parse as records" in damage.notes[0]


def test_damaged_file_describes_what_it_still_holds(intact: Facts, tmp_path: Path) -> None:
    data, facts = intact
    cut = (facts[6].start + facts[6].end) // 2
    path = write(tmp_path, data[:cut])
    kept = [m for c in facts[:6] for m in c.messages]
    with open_log(path) as log:
        assert log.time_range() == (min(t for _, t, _ in kept), max(t for _, t, _ in kept))
        counts = {topic: info.count for topic, info in log.topics().items()}
        assert counts == dict(Counter(topic for topic, _, _ in kept))
        with pytest.raises(LogError, match=r"has no topic /scan .*\(the log is damaged: cut\.mcap"):
            require_topics(log, {"range": "/scan"})


def _top_level_records(data: bytes) -> list[tuple[int, int]]:
    """(opcode, offset) of each record after the magic, up to the data end."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        out.append((opcode, pos))
        if opcode == 0x0F:  # data end
            break
        pos += 9 + length
    return out


@pytest.mark.parametrize(("opcode", "kind"), [(0x03, "schema"), (0x04, "channel")])
def test_malformed_schema_or_channel_record_in_a_scan_is_damage(
    tmp_path: Path, opcode: int, kind: str
) -> None:
    path = write_mcap(
        tmp_path / "plain.mcap", robot_messages(JAZZY, readings=10), JAZZY, chunked=False
    )
    data = bytearray(path.read_bytes()[:-20])  # no footer: read by scanning
    first = next(pos for op, pos in _top_level_records(bytes(data)) if op == opcode)
    # the record's first string length (after the u16 id) now runs past the record
    struct.pack_into("<I", data, first + 9 + 2, 0xFFFFFF)
    broken = write(tmp_path, bytes(data), "broken.mcap")
    with open_log(broken) as log:
        list(log.iter_windows(list(log.topics())))
        notes = log.damage.notes
    assert any(f"the {kind} record at byte {first:,} is malformed" in n for n in notes), notes


def test_running_out_of_memory_while_decompressing_is_not_damage(
    intact: Facts, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sonarcal.errors import OutOfMemoryError
    from sonarcal.logs.rosio.mcap import chunks as _chunks

    class Exhausted:
        def decompress(self, raw: bytes, max_output_size: int = 0) -> bytes:
            raise MemoryError

    monkeypatch.setattr(_chunks, "_ZSTD", Exhausted())
    path = write(tmp_path, intact[0], "log.mcap")
    with open_log(path) as log, pytest.raises(OutOfMemoryError, match="out of memory"):
        list(log.iter_windows(list(log.topics())))
