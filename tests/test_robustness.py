"""Damaged, hostile and odd inputs through the real CLI: clean errors, counted losses, no leftovers.

Most cases run ``python -m sonarcal`` in a subprocess and check the exit code, that no traceback
was printed, what the warning says, and that no output (or temporary file) is left on failure.
"""

from __future__ import annotations

import errno
import itertools
import json
import math
import os
import pickle
import signal
import stat
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sonarcal.core.npzfile import read_npz, write_npz
from sonarcal.core.samples import DEFAULT_FIELD_OF_VIEW, SensorLimits, load_samples
from sonarcal.errors import SonarcalError
from sonarcal.labels.extract import ExtractOptions, extract_samples
from sonarcal.logs.totals import Limits, add_limits
from tests.conftest import assert_clean_error, assert_same_bytes, run_sonarcal
from tests.test_rosio_support import HUMBLE, robot_messages, write_mcap

KINDS = {
    1: "header",
    2: "footer",
    3: "schema",
    4: "channel",
    6: "chunk",
    7: "message index",
    8: "chunk index",
    11: "statistics",
    12: "metadata",
    13: "metadata index",
    14: "summary offset",
    15: "data end",
}


def records(data: bytes) -> list[tuple[str, int, int]]:
    """(kind, start, end) of every top-level record of an MCAP file (a small test oracle)."""
    out, pos = [], 8
    while pos + 9 <= len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((KINDS.get(opcode, str(opcode)), pos, pos + 9 + length))
        pos += 9 + length
    return out


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("robust") / "log.mcap"
    result = run_sonarcal("simulate", "-o", path, "--episodes", 40, "--seed", 11)
    assert result.returncode == 0, result.stderr
    return path


@pytest.fixture(scope="module")
def intact(log: Path) -> np.ndarray:
    return extract_samples([log], ExtractOptions()).samples.stamps


def _no_leftovers(folder: Path, *keep: str) -> None:
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(keep), names


def test_truncation_inside_every_record_kind(log: Path, intact: np.ndarray, tmp_path: Path) -> None:
    data = log.read_bytes()
    spans = records(data)
    seen: dict[str, tuple[int, int]] = {}
    for kind, start, end in spans:
        seen.setdefault(kind, (start, end))
    assert {
        "header",
        "schema",
        "channel",
        "metadata",
        "chunk",
        "message index",
        "data end",
        "statistics",
        "chunk index",
        "summary offset",
        "footer",
    } <= set(seen)
    first_chunk_end = seen["chunk"][1]
    for kind, (start, end) in sorted(seen.items(), key=lambda item: item[1]):
        cut = tmp_path / f"cut-{kind.replace(' ', '_')}.mcap"
        cut.write_bytes(data[: (start + end) // 2])
        out = tmp_path / "out" / f"{kind}.npz"
        out.parent.mkdir(exist_ok=True)
        result = run_sonarcal("extract", cut, "-o", out)
        assert "Traceback" not in result.stderr, (kind, result.stderr)
        if result.returncode == 0:
            got = load_samples(out)
            assert len(got) <= len(intact)
            np.testing.assert_array_equal(got.stamps, intact[: len(got)])
            if len(got) < len(intact):
                assert "warning: damaged input:" in result.stderr, kind
        else:  # no complete chunk before the cut: one clear line saying so, no file
            error = assert_clean_error(result)
            assert not out.exists()
            assert start < first_chunk_end, (kind, error)
            assert "damaged" in error or "MCAP" in error, error


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(fraction=st.floats(0.0, 1.0))
def test_any_truncation_yields_exactly_the_readings_of_complete_chunks(
    log: Path, intact: np.ndarray, tmp_path: Path, fraction: float
) -> None:
    data = log.read_bytes()
    cut_at = int(8 + fraction * (len(data) - 8))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:cut_at])
    complete_end = max(
        (end for kind, _, end in records(data) if kind == "chunk" and end <= cut_at), default=0
    )
    # readings (stamps) inside chunks that end before the cut
    starts = [(s, e) for kind, s, e in records(data) if kind == "chunk"]
    chunk_times = _chunk_time_ranges(data, starts)
    expected = sum(
        int(np.count_nonzero((intact * 1e9 >= lo) & (intact * 1e9 <= hi)))
        for (s, e), (lo, hi) in zip(starts, chunk_times, strict=True)
        if e <= complete_end
    )
    if expected == 0:
        with pytest.raises(SonarcalError):
            extract_samples([cut], ExtractOptions())
        return
    got = extract_samples([cut], ExtractOptions()).samples
    assert len(got) == expected
    np.testing.assert_array_equal(got.stamps, intact[:expected])


def _chunk_time_ranges(data: bytes, spans: list[tuple[int, int]]) -> list[tuple[int, int]]:
    return [struct.unpack_from("<QQ", data, start + 9) for start, _ in spans]


@settings(
    max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(position=st.floats(0.0, 1.0), value=st.integers(1, 255))
def test_a_flipped_byte_anywhere_is_salvaged_or_refused_cleanly(
    log: Path, intact: np.ndarray, tmp_path: Path, position: float, value: int
) -> None:
    data = bytearray(log.read_bytes())
    data[int(position * (len(data) - 1))] ^= value
    flipped = tmp_path / "flipped.mcap"
    flipped.write_bytes(bytes(data))
    out = tmp_path / "flipped.npz"
    out.unlink(missing_ok=True)
    result = run_sonarcal("extract", flipped, "-o", out)
    assert "Traceback" not in result.stderr
    if result.returncode == 0:
        assert len(load_samples(out)) <= len(intact)
    else:
        assert_clean_error(result)
        assert not out.exists()


def test_strict_refuses_damage_and_writes_nothing(log: Path, tmp_path: Path) -> None:
    data = log.read_bytes()
    chunk = [r for r in records(data) if r[0] == "chunk"][2]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: (chunk[1] + chunk[2]) // 2])
    error = assert_clean_error(run_sonarcal("extract", cut, "-o", tmp_path / "s.npz", "--strict"))
    assert "damaged" in error
    _no_leftovers(tmp_path, "cut.mcap")


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("empty.mcap", b"", "empty"),
        ("text.mcap", b"this is not a log\n", "not an MCAP file"),
        ("bag", None, "without metadata.yaml"),
    ],
)
def test_files_that_are_not_logs(
    tmp_path: Path, name: str, content: bytes | None, message: str
) -> None:
    target = tmp_path / name
    if content is None:
        target.mkdir()
    else:
        target.write_bytes(content)
    error = assert_clean_error(run_sonarcal("extract", target, "-o", tmp_path / "s.npz"))
    assert message in error
    assert not (tmp_path / "s.npz").exists()


def test_an_mcap_of_another_profile_is_refused(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "json.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="test")
        schema = writer.register_schema("Foo", "jsonschema", b"{}")
        channel = writer.register_channel("/sonar/range", "json", schema)
        writer.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        writer.finish()
    error = assert_clean_error(run_sonarcal("extract", path, "-o", tmp_path / "s.npz"))
    assert "ros2" in error or "cdr" in error


def test_crafted_object_array_is_refused_by_every_reader(tmp_path: Path) -> None:
    evil = tmp_path / "evil.npz"
    np.savez(
        evil,
        meta=np.array('{"kind": "samples", "format_version": 1}'),
        ranges=np.array([object()], dtype=object),
    )
    for args in (("train", evil, "-o", tmp_path / "m.npz"), ("evaluate", evil, evil)):
        error = assert_clean_error(run_sonarcal(*args))
        assert "object array" in error or "pickle" in error


def _scramble_member(source: Path, target: Path, member: str) -> None:
    """Copy ``source`` with bytes inside ``member``'s deflate stream inverted (its CRC, checked
    only after inflating, is never reached: zlib fails first)."""
    info = zipfile.ZipFile(source).getinfo(member)
    data = bytearray(source.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    for k in range(start + 20, start + 60):
        data[k] ^= 0xFF
    target.write_bytes(bytes(data))


def test_a_corrupt_npz_member_is_a_clean_error_for_every_reader(log: Path, tmp_path: Path) -> None:
    samples, model = tmp_path / "s.npz", tmp_path / "m.npz"
    assert run_sonarcal("extract", log, "-o", samples).returncode == 0
    assert run_sonarcal("train", samples, "-o", model).returncode == 0
    bad_model, bad_samples = tmp_path / "bad_m.npz", tmp_path / "bad_s.npz"
    _scramble_member(model, bad_model, "meta.npy")
    _scramble_member(samples, bad_samples, "labels.npy")
    for args, bad in (
        (("info", bad_model), bad_model),
        (("evaluate", bad_model, samples), bad_model),
        (("plot", bad_model, "-o", tmp_path / "f.png"), bad_model),
        (("convert", log, "--model", bad_model, "-o", tmp_path / "g.mcap"), bad_model),
        (("train", bad_samples, "-o", tmp_path / "x.npz"), bad_samples),
    ):
        error = assert_clean_error(run_sonarcal(*args))
        assert f"{bad} is" in error, (args, error)
        assert ".npz file" in error, (args, error)


def test_no_output_writes_over_an_input_even_with_force(log: Path, tmp_path: Path) -> None:
    samples, model = tmp_path / "s.npz", tmp_path / "m.npz"
    assert run_sonarcal("extract", log, "-o", samples).returncode == 0
    assert run_sonarcal("train", samples, "-o", model).returncode == 0
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "part.mcap").write_bytes(log.read_bytes())
    room, config = tmp_path / "room.toml", tmp_path / "sim.toml"
    room.write_text("[room]\nouter = [[0, 0], [4, 0], [4, 4], [0, 4]]\n")
    config.write_text('[world]\nfile = "room.toml"\n')
    ring = tmp_path / "ring.toml"
    ring.write_text("[[transducer]]\nx = 0.1\ny = 0.0\nheading_deg = 0.0\n")
    before = {p: p.read_bytes() for p in (log, samples, model, bag / "part.mcap", ring, room)}
    for args, output, what in (
        (("extract", log, "-o", log), log, "also an input"),
        (
            ("extract", bag, "-o", bag / "part.mcap"),
            bag / "part.mcap",
            f"inside the input folder {bag}",
        ),
        (("convert", log, "--model", model, "-o", log), log, "also an input"),
        (("convert", log, "--model", model, "-o", model), model, "also an input"),
        (("train", samples, "-o", samples), samples, "also an input"),
        (("simulate", "--config", model, "-o", model), model, "also an input"),
        (("simulate", "--ring", ring, "-o", ring), ring, "also an input"),
        (("simulate", "--config", config, "-o", room), room, "also an input"),
        (
            ("extract", bag, "-o", bag / "new.npz"),
            bag / "new.npz",
            f"inside the input folder {bag}",
        ),
        (("extract", log, "--ring", ring, "-o", ring), ring, "also an input"),
    ):
        error = assert_clean_error(run_sonarcal(*args, "--force"))
        assert error == f"error: {output} is {what}: write the output to another file"
    assert {p: p.read_bytes() for p in before} == before


def test_an_input_given_twice_is_refused(log: Path, tmp_path: Path) -> None:
    samples = tmp_path / "s.npz"
    assert run_sonarcal("extract", log, "-o", samples).returncode == 0
    same = tmp_path / "link.mcap"
    same.symlink_to(log)
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "a.mcap").write_bytes(log.read_bytes())
    folder_and_file = assert_clean_error(
        run_sonarcal("extract", bag, bag / "a.mcap", "-o", tmp_path / "y.npz")
    )
    assert folder_and_file == (
        f"error: {bag / 'a.mcap'} is a file of the input folder {bag} (inputs 1 and 2): give one "
        "of them"
    )
    for args, twice in (
        (("extract", log, same, "-o", tmp_path / "x.npz"), same),
        (("convert", log, log, "--model", tmp_path / "m.npz", "-o", tmp_path / "g.mcap"), log),
        (("train", samples, samples, "-o", tmp_path / "m.npz"), samples),
    ):
        error = assert_clean_error(run_sonarcal(*args))
        assert error == f"error: {twice} is given twice (inputs 1 and 2): give each input once"


def test_a_log_copied_under_another_name_is_said_to_count_twice(log: Path, tmp_path: Path) -> None:
    """Two names for one recording's bytes (a folder holding a copy, or both given) used to be
    labelled twice without a word; train is told when two samples files come from one log."""
    twin = tmp_path / "twin"
    twin.mkdir()
    for name in ("a.mcap", "b.mcap"):
        (twin / name).write_bytes(log.read_bytes())
    copied = (
        f"{twin / 'b.mcap'} holds the same bytes as {twin / 'a.mcap'} (one log under two names)"
    )
    for inputs, out in (([twin], "folder.npz"), ([twin / "a.mcap", twin / "b.mcap"], "both.npz")):
        result = run_sonarcal("extract", *inputs, "-o", tmp_path / out)
        assert result.returncode == 0, result.stderr
        assert f"warning: {copied}: its readings are labelled twice" in result.stderr
    one, other, stats = tmp_path / "one.npz", tmp_path / "other.npz", tmp_path / "other-stats.npz"
    for source, out, *flags in (
        (log, one),
        (twin / "a.mcap", other),
        (twin / "b.mcap", stats, "--stats"),
    ):
        made = run_sonarcal("extract", source, "-o", out, *flags)
        assert made.returncode == 0, made.stderr
        assert "same bytes" not in made.stderr
    for second in (other, stats):
        trained = run_sonarcal("train", one, second, "-o", tmp_path / f"m-{second.stem}.npz")
        assert trained.returncode == 0, trained.stderr
        assert f"warning: {one} and {second} hold samples of one log (sha256 " in trained.stderr
    another, theirs = tmp_path / "another.mcap", tmp_path / "another.npz"
    assert run_sonarcal("simulate", "-o", another, "--episodes", 20, "--seed", 7).returncode == 0
    assert run_sonarcal("extract", another, "-o", theirs).returncode == 0
    apart = run_sonarcal("train", one, theirs, "-o", tmp_path / "m-apart.npz")
    assert apart.returncode == 0, apart.stderr
    assert "weigh twice" not in apart.stderr
    for name, source in (("bag_a", log), ("bag_b", another)):  # side files alike: no matter
        (tmp_path / name).mkdir()
        (tmp_path / name / "log.mcap").write_bytes(source.read_bytes())
        (tmp_path / name / ".gitkeep").write_bytes(b"")
    bags = run_sonarcal("extract", tmp_path / "bag_a", tmp_path / "bag_b", "-o", tmp_path / "b.npz")
    assert bags.returncode == 0, bags.stderr
    assert "same bytes" not in bags.stderr


def test_readings_that_make_no_sample_are_refused_with_the_reason(tmp_path: Path) -> None:
    """An odometry node started after the readings, or a driver giving min_range > max_range:
    extract used to write an empty samples file and exit 0 (train then blamed the contact
    topic), or say "no valid range readings" without why."""
    messages = robot_messages(HUMBLE, readings=30)
    last_reading = max(m.log_time for m in messages if m.topic == "/sonar/range")
    late = [m for m in messages if m.topic != "/odom" or m.log_time > last_reading + 50_000_000]
    error = assert_clean_error(
        run_sonarcal(
            "extract", write_mcap(tmp_path / "late.mcap", late, HUMBLE), "-o", tmp_path / "a.npz"
        )
    )
    assert error == (
        f"error: {tmp_path / 'late.mcap'}: none of its 30 range readings made a sample (30 had no "
        "odometry on /odom within --max-gap 1 s of them): check the odometry topic"
    )
    for m in messages:
        if m.topic == "/sonar/range":
            m.obj.min_range, m.obj.max_range = m.obj.max_range, m.obj.min_range
    error = assert_clean_error(
        run_sonarcal(
            "extract",
            write_mcap(tmp_path / "swapped.mcap", messages, HUMBLE),
            "-o",
            tmp_path / "b.npz",
        )
    )
    assert error.endswith(
        "of 30 readings, 0 NaN and 30 outside their sensor's [min_range, max_range], 30 from "
        "messages whose min_range is above their max_range"
    )
    assert list(tmp_path.glob("*.npz")) == []


def test_contact_points_no_transform_places_are_said_to_be_guessed(tmp_path: Path) -> None:
    """A bumper's point in a frame the log does not place used to be replaced without a word."""
    messages = robot_messages(HUMBLE, readings=30)
    contacts = [m for m in messages if m.topic == "/bumper/contact"]
    for m, frame in zip(contacts, itertools.cycle(["bumper_link", "", "base_link"]), strict=False):
        m.obj.header.frame_id = frame
    log = write_mcap(tmp_path / "bumper.mcap", messages, HUMBLE)
    result = run_sonarcal("extract", log, "-o", tmp_path / "s.npz")
    assert result.returncode == 0, result.stderr
    guessed = ": their hits were put on the robot's edge in the direction it was driving"
    assert f"warning: 1 contact point(s) without a frame_id{guessed}" in result.stderr
    assert (
        "warning: 2 contact point(s) in frame 'bumper_link', which no transform places on the "
        f"robot{guessed}"
    ) in result.stderr
    assert "base_link" not in result.stderr


def test_a_mount_off_the_odometry_body_frame_is_named_as_such(tmp_path: Path) -> None:
    """base_link -> sonar is on /tf_static but the odometry's body is base_footprint: the
    warning said no transform placed the sonar at all."""
    messages = robot_messages(HUMBLE, readings=30)
    for m in messages:
        if m.topic == "/odom":
            m.obj.child_frame_id = "base_footprint"
    log = write_mcap(tmp_path / "footprint.mcap", messages, HUMBLE)
    result = run_sonarcal("extract", log, "-o", tmp_path / "s.npz")
    assert result.returncode == 0, result.stderr
    assert (
        "warning: sensor frame 'sonar' is placed under 'base_link', which no transform connects "
        "to the odometry's body frame 'base_footprint' (a base_footprint -> base_link transform "
        "is missing); assumed at the body origin facing forward"
    ) in result.stderr
    for m in messages:  # a ROS 1 style name that nothing places is not "placed under" itself
        if m.topic == "/sonar/range":
            m.obj.header.frame_id = "/sonar_unplaced"
    slashed = write_mcap(tmp_path / "slash.mcap", messages, HUMBLE)
    result = run_sonarcal("extract", slashed, "-o", tmp_path / "t.npz")
    assert "places sensor frame '/sonar_unplaced' on the robot" in result.stderr
    assert "placed under" not in result.stderr


def test_a_range_message_recorded_twice_is_read_once(tmp_path: Path) -> None:
    """Merged bags repeat messages: each copy used to become a sample of its own (a path of no
    length, no hit), halving the hit rate at its range without a word."""
    messages = robot_messages(HUMBLE, readings=30)
    twice = [c for m in messages for c in ([m, m] if m.topic == "/sonar/range" else [m])]
    once = write_mcap(tmp_path / "once.mcap", messages, HUMBLE)
    doubled = write_mcap(tmp_path / "twice.mcap", twice, HUMBLE)
    results = [
        run_sonarcal("extract", log, "-o", tmp_path / f"{log.stem}.npz", "--json")
        for log in (once, doubled)
    ]
    assert all(r.returncode == 0 for r in results), results[1].stderr
    summary = [json.loads(r.stdout) for r in results]
    assert summary[1]["dropped"]["duplicate"] == 30
    assert summary[0]["dropped"]["duplicate"] == 0
    assert summary[1]["samples"] == summary[0]["samples"]
    assert "warning: 30 range reading(s) repeating one already read" in results[1].stderr
    a, b = (load_samples(tmp_path / f"{log.stem}.npz") for log in (once, doubled))
    np.testing.assert_array_equal(a.labels, b.labels)


def test_an_odometry_topic_of_another_type_is_named(log: Path, tmp_path: Path) -> None:
    """A pose topic given as --odom-topic failed deep in the decoder, naming a field."""
    result = run_sonarcal(
        "extract", log, "-o", tmp_path / "s.npz", "--odom-topic", "/ground_truth/pose"
    )
    assert assert_clean_error(result) == (
        f"error: {log}: odometry topic /ground_truth/pose is geometry_msgs/msg/PoseStamped; "
        "--odom-topic needs nav_msgs/msg/Odometry"
    )


def test_force_never_replaces_a_pipe_and_writes_through_a_link(log: Path, tmp_path: Path) -> None:
    """--force used to rename a regular file over a FIFO, a device (-o /dev/null as root) or a
    link."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    error = assert_clean_error(run_sonarcal("extract", log, "-o", fifo, "--force"))
    assert error == (
        f"error: {fifo} is not a regular file (a device, pipe or socket): it is never replaced, "
        "even with --force; write the output to a file"
    )
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    target, link = tmp_path / "samples.npz", tmp_path / "latest.npz"
    target.write_bytes(b"old")
    link.symlink_to(target.name)
    result = run_sonarcal("extract", log, "-o", link, "--force")
    assert result.returncode == 0, result.stderr
    assert link.is_symlink()
    assert len(load_samples(target)) > 0  # the file the link names holds the new samples


def test_sigterm_leaves_no_temporary_file(tmp_path: Path) -> None:
    """kill, timeout or a batch system's time limit left a hidden .part file of up to 90 MB."""
    out = tmp_path / "long.mcap"
    child = subprocess.Popen(
        [sys.executable, "-m", "sonarcal", "simulate", "-o", str(out), "--episodes", "100000"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".long.mcap.*.part")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(tmp_path.glob(".long.mcap.*.part")), "the simulation never started writing"
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=60)
    assert child.returncode == 143
    assert "error: terminated (SIGTERM); no output was written" in err
    assert list(tmp_path.iterdir()) == []


def test_a_figure_of_a_damaged_log_says_what_was_lost(log: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[: log.stat().st_size * 2 // 3])
    result = run_sonarcal("plot", "-o", tmp_path / "w.png", "--log", cut, "--json")
    assert result.returncode == 0, result.stderr
    damage = json.loads(result.stdout)["damage"]
    assert len(damage) == 1
    assert damage[0].startswith(f"{cut.name}: file ends at byte ")
    assert result.stderr.splitlines() == [
        "warning: damaged input: the figure shows what was still read",
        f"warning: {damage[0]}",
    ]
    assert json.loads(result.stdout)["data_lost"] is True
    whole = run_sonarcal("plot", "-o", tmp_path / "x.png", "--log", log, "--json")
    assert json.loads(whole.stdout)["damage"] == []
    assert whole.stderr == ""
    bag = tmp_path / "bag"  # a note that lost nothing has no 'damaged input' line
    bag.mkdir()
    (bag / "a.mcap").write_bytes(log.read_bytes())
    noted = run_sonarcal("plot", "-o", tmp_path / "b.png", "--log", bag)
    assert noted.stderr.splitlines() == [
        "warning: bag: the folder has no metadata.yaml: read its 1 .mcap file(s) in name order"
    ]


def test_a_note_without_a_loss_is_not_called_damage(log: Path, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "a.mcap").write_bytes(log.read_bytes())
    result = run_sonarcal("extract", bag, "-o", tmp_path / "s.npz")
    assert result.returncode == 0, result.stderr
    assert result.stderr.splitlines() == [
        "warning: bag: the folder has no metadata.yaml: read its 1 .mcap file(s) in name order"
    ]


def test_a_cut_inside_a_record_before_the_data_end_is_a_loss(log: Path, tmp_path: Path) -> None:
    data = log.read_bytes()
    _, start, end = next(r for r in records(data) if r[0] == "channel")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: (start + end) // 2])
    result = run_sonarcal("info", cut)
    assert result.returncode == 0, result.stderr
    assert (
        f"warning: cut.mcap: file ends at byte {(start + end) // 2:,} inside the channel record "
        f"at byte {start:,} before the end of its data: whatever the recording held after it "
        "was lost"
    ) in result.stderr
    assert "an unknown number of message(s) lost" in result.stdout
    _, start, end = next(r for r in records(data) if r[0] == "data end")
    cut.write_bytes(data[: start + 5])  # inside the data end record: every chunk is whole
    result = run_sonarcal("info", cut)
    assert (
        "inside its data end record, after its last complete chunk: read by scanning, nothing lost"
    ) in result.stderr
    assert "0 chunk(s) lost, 0 message(s) lost" in result.stdout


def _sonar_log(folder: Path, name: str, sonar: str) -> Path:
    """A 20-episode simulated log whose sonar has the ``[sonar]`` settings ``sonar``."""
    config = folder / f"{name}.toml"
    config.write_text(f"[sonar]\n{sonar}\n")
    path = folder / f"{name}.mcap"
    made = run_sonarcal("simulate", "--config", config, "-o", path, "--episodes", 20)
    assert made.returncode == 0, made.stderr
    return path


def test_logs_and_samples_of_sensors_with_other_limits_are_said_to_differ(
    log: Path, tmp_path: Path
) -> None:
    short = _sonar_log(tmp_path, "short", "max_range = 3.0")
    narrow = _sonar_log(tmp_path, "narrow", "field_of_view = 0.5")
    for other, warning in (
        (short, "limits (sonar: 0.15–5 m, sonar: 0.15–3 m); the samples record 0.15–5 m"),
        (narrow, "fields of view (sonar: 30°, sonar: 28.6479°); the samples record the first"),
    ):
        both = run_sonarcal("extract", log, other, "-o", tmp_path / f"{other.stem}-both.npz")
        assert both.returncode == 0, both.stderr
        assert f"warning: sensors report different {warning}" in both.stderr
    for name, source in (("long.npz", log), ("short.npz", short)):
        assert run_sonarcal("extract", source, "-o", tmp_path / name).returncode == 0
    trained = run_sonarcal(
        "train", tmp_path / "long.npz", tmp_path / "short.npz", "-o", tmp_path / "m.npz"
    )
    assert trained.returncode == 0, trained.stderr
    assert (
        f"warning: the inputs' sensors report different limits ({tmp_path / 'long.npz'}: "
        f"0.15–5 m, {tmp_path / 'short.npz'}: 0.15–3 m); the model is trained for 0.15–5 m"
    ) in trained.stderr


def test_limits_keep_one_entry_per_distinct_value_an_unknown_beam_included() -> None:
    limits: Limits = {}
    unknown = [(0.15, 5.0, float("nan")) for _ in range(100)]  # a NaN per reading, as decoded
    add_limits(limits, "sonar", unknown)
    add_limits(limits, "sonar", pickle.loads(pickle.dumps(unknown[:1])))  # a worker's NaN
    add_limits(limits, "sonar", [(0.15, 5.0, 0.0)])  # 0: unknown too
    add_limits(limits, "sonar", [(0.15, 3.0, 0.5)])
    assert len(limits["sonar"]) == 2
    assert limits["sonar"][1] == (0.15, 3.0, 0.5)
    assert limits["sonar"][0][:2] == (0.15, 5.0)
    assert math.isnan(limits["sonar"][0][2])


def test_convert_says_when_an_input_starts_before_the_ones_before_it_end(
    log: Path, tmp_path: Path
) -> None:
    samples, model = tmp_path / "s.npz", tmp_path / "m.npz"
    assert run_sonarcal("extract", log, "-o", samples).returncode == 0
    assert run_sonarcal("train", samples, "-o", model).returncode == 0
    again = tmp_path / "again.mcap"  # another recording of the same times
    again.write_bytes(log.read_bytes())
    both = run_sonarcal("convert", log, again, "--model", model, "-o", tmp_path / "g.mcap")
    assert both.returncode == 0, both.stderr
    warned = [line for line in both.stderr.splitlines() if "before the last reading" in line]
    assert len(warned) == 1
    assert warned[0].startswith(f"warning: {again} starts ")
    assert warned[0].endswith(
        "(give a split recording's files in time order, and other recordings to other runs)"
    )
    one = run_sonarcal("convert", log, "--model", model, "-o", tmp_path / "one.mcap")
    assert "before the last reading" not in one.stderr


def test_samples_without_labels_cannot_train(tmp_path: Path) -> None:
    samples = tmp_path / "unlabelled.npz"
    write_npz(
        samples,
        {
            "ranges": np.ones(5, np.float32),
            "labels": np.full((5, 16, 16), -1, np.int8),
            "stamps": np.arange(5.0),
        },
        {
            "kind": "samples",
            "format_version": 1,
            "grid": {"cells": 16, "resolution": 0.25},
            "sensor": {"min_range": 0.15, "max_range": 5.0, "field_of_view": None},
        },
        force=False,
    )
    error = assert_clean_error(run_sonarcal("train", samples, "-o", tmp_path / "m.npz"))
    assert "label" in error
    _no_leftovers(tmp_path, "unlabelled.npz")


@pytest.mark.parametrize(
    ("toml", "key"),
    [
        ("[sonar]\nbeam_widht = 0.5\n", "sonar.beam_widht"),
        ("[drive]\nsegments = 'five'\n", "drive.segments"),
        ("[robot]\nradius = -1.0\n", "robot.radius"),
        ("[nonsense]\nx = 1\n", "nonsense"),
        ("not toml [", "TOML"),
    ],
)
def test_bad_configs_name_the_key(tmp_path: Path, toml: str, key: str) -> None:
    config = tmp_path / "c.toml"
    config.write_text(toml)
    error = assert_clean_error(
        run_sonarcal("simulate", "-o", tmp_path / "x.mcap", "--config", config)
    )
    assert key in error
    _no_leftovers(tmp_path, "c.toml")


def test_a_full_disk_is_a_clear_error_and_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from typer.testing import CliRunner

    from sonarcal.cli import app
    from sonarcal.logs.rosio.mcap import batchwriter as _mcapwriter

    written = {"bytes": 0}
    original = _mcapwriter.BatchMcapWriter._write

    def filling_up(self: _mcapwriter.BatchMcapWriter, data: bytes) -> None:
        written["bytes"] += len(data)
        if written["bytes"] > 200_000:
            raise OSError(errno.ENOSPC, "No space left on device")
        original(self, data)

    monkeypatch.setattr(_mcapwriter.BatchMcapWriter, "_write", filling_up)
    result = CliRunner().invoke(
        app, ["simulate", "-o", str(tmp_path / "x.mcap"), "--episodes", "200"]
    )
    assert result.exit_code == 1
    assert "no space left" in result.output
    _no_leftovers(tmp_path)


def test_same_seed_gives_byte_identical_samples_and_models(log: Path, tmp_path: Path) -> None:
    for name in ("a", "b"):
        assert run_sonarcal("extract", log, "-o", tmp_path / f"{name}.npz").returncode == 0
        assert (
            run_sonarcal(
                "train", tmp_path / f"{name}.npz", "-o", tmp_path / f"m{name}.npz"
            ).returncode
            == 0
        )
    assert_same_bytes(tmp_path / "a.npz", tmp_path / "b.npz")
    assert_same_bytes(tmp_path / "ma.npz", tmp_path / "mb.npz")


# --- odd values in otherwise valid logs --------------------------------------------------------

ODOM = "/wheel_odom"


def _extract_bag(folder: Path, edit: object) -> tuple[object, object]:
    from tests.test_extract import _options, write_robot_bag

    bag = write_robot_bag(folder, edit=edit)  # type: ignore[arg-type]
    result = extract_samples([bag], _options())
    return result.samples, result


def _cells(labels: np.ndarray, value: int) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in np.argwhere(labels == value)}


def test_nan_and_duplicate_odometry_changes_nothing(tmp_path: Path) -> None:
    from tests.test_extract import FREE_1, HIT_1

    def edit(messages: list, t: object) -> list:
        out = []
        for topic, kind, time_ns, msg in messages:
            out.append((topic, kind, time_ns, msg))
            if topic == ODOM:
                out.append((topic, kind, time_ns, msg))  # a duplicate stamp
                broken = t["nav_msgs/msg/Odometry"](  # type: ignore[index]
                    header=msg.header,
                    child_frame_id=msg.child_frame_id,
                    pose=t["geometry_msgs/msg/PoseWithCovariance"](  # type: ignore[index]
                        pose=t["geometry_msgs/msg/Pose"](  # type: ignore[index]
                            position=t["geometry_msgs/msg/Point"](x=float("nan"), y=0.0, z=0.0),  # type: ignore[index]
                            orientation=msg.pose.pose.orientation,
                        ),
                        covariance=msg.pose.covariance,
                    ),
                    twist=msg.twist,
                )
                out.append((topic, kind, time_ns + 1, broken))
        return out

    samples, _ = _extract_bag(tmp_path / "bag", edit)
    assert _cells(samples.labels[0], 0) == FREE_1  # type: ignore[attr-defined]
    assert _cells(samples.labels[0], 1) == HIT_1  # type: ignore[attr-defined]


def test_readings_without_motion_free_only_the_robots_cell(tmp_path: Path) -> None:
    def edit(messages: list, t: object) -> list:
        first = next(m for m in messages if m[0] == ODOM)
        return [(m[0], m[1], m[2], first[3]) if m[0] == ODOM else m for m in messages]

    samples, _ = _extract_bag(tmp_path / "bag", edit)
    assert len(samples) == 2  # type: ignore[arg-type]
    for labels in samples.labels:  # type: ignore[attr-defined]
        assert _cells(labels, 0) == {(8, 7)}  # the centre sits 0.15 m behind the sensor
    assert _cells(samples.labels[0], 1) == {(8, 8)}  # type: ignore[attr-defined]  # bumped at rest
    assert _cells(samples.labels[1], 1) == set()  # type: ignore[attr-defined]


def test_a_contact_after_the_odometry_ends_gives_no_hit(tmp_path: Path) -> None:
    def edit(messages: list, t: object) -> list:
        return [
            m for m in messages if not (m[0] == ODOM and m[2] > 1_700_000_000 * 10**9 + 3 * 10**9)
        ]

    samples, result = _extract_bag(tmp_path / "bag", edit)
    assert _cells(samples.labels[0], 1) == set()  # type: ignore[attr-defined]
    assert len(samples) == 1  # type: ignore[arg-type]  # the second reading has no odometry
    assert result.summary.dropped.no_odometry == 1  # type: ignore[attr-defined]


# --- the later commands: convert, plot, info ----------------------------------------------------


@pytest.fixture(scope="module")
def model(log: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("robust-model")
    assert run_sonarcal("extract", log, "-o", folder / "s.npz").returncode == 0
    result = run_sonarcal("train", folder / "s.npz", "-o", folder / "m.npz")
    assert result.returncode == 0, result.stderr
    return folder / "m.npz"


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.9])
def test_convert_salvages_a_cut_log_and_strict_refuses_it(
    log: Path, model: Path, tmp_path: Path, fraction: float
) -> None:
    data = log.read_bytes()
    chunks = [r for r in records(data) if r[0] == "chunk"]
    chunk = chunks[int(fraction * (len(chunks) - 1))]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: (chunk[1] + chunk[2]) // 2])
    result = run_sonarcal("convert", cut, "--model", model, "-o", tmp_path / "g.mcap")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert "warning: damaged input: 1 chunk(s)" in result.stderr
    strict = run_sonarcal("convert", cut, "--model", model, "-o", tmp_path / "s.mcap", "--strict")
    assert "--strict" in assert_clean_error(strict)
    _no_leftovers(tmp_path, "cut.mcap", "g.mcap")


def test_info_reports_damage_instead_of_failing(log: Path, tmp_path: Path) -> None:
    data = bytearray(log.read_bytes())
    chunk = [r for r in records(bytes(data)) if r[0] == "chunk"][3]
    data[chunk[2] - 20] ^= 0x55
    flipped = tmp_path / "flipped.mcap"
    flipped.write_bytes(bytes(data))
    result = run_sonarcal("info", flipped)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert "1 chunk(s) lost" in result.stdout + result.stderr


def test_plot_and_info_refuse_a_crafted_model(tmp_path: Path) -> None:
    evil = tmp_path / "evil.npz"
    np.savez(
        evil,
        meta=np.array('{"kind": "model", "format_version": 1}'),
        weights=np.array([object()], dtype=object),
    )
    for args in (
        ("plot", evil, "-o", tmp_path / "f.png"),
        ("info", evil),
        ("convert", "x.mcap", "--model", evil, "-o", tmp_path / "g.mcap"),
    ):
        result = run_sonarcal(*args)
        assert result.returncode == 1, (args, result.stderr)
        assert "Traceback" not in result.stderr
    _no_leftovers(tmp_path, "evil.npz")


def test_same_inputs_give_byte_identical_figures_and_grids(
    log: Path, model: Path, tmp_path: Path
) -> None:
    for name in ("a", "b"):
        assert run_sonarcal("plot", model, "-o", tmp_path / f"{name}.png").returncode == 0
        result = run_sonarcal("convert", log, "--model", model, "-o", tmp_path / f"{name}.mcap")
        assert result.returncode == 0, result.stderr
    assert_same_bytes(tmp_path / "a.png", tmp_path / "b.png")
    assert_same_bytes(tmp_path / "a.mcap", tmp_path / "b.mcap")


def test_a_field_of_view_of_zero_is_unknown_from_extract_to_convert(tmp_path: Path) -> None:
    """Drivers that do not know the beam publish ``field_of_view = 0``; a model's meta may hold a
    negative one: every stage runs, records it as unknown and warns, convert uses 30°."""
    config = tmp_path / "fov0.toml"
    config.write_text("[sonar]\nfield_of_view = 0.0\n")
    log, samples, model = tmp_path / "fov0.mcap", tmp_path / "s.npz", tmp_path / "m.npz"
    assert (
        run_sonarcal("simulate", "--config", config, "-o", log, "--episodes", "30").returncode == 0
    )
    for args in (("extract", log, "-o", samples), ("train", samples, "-o", model)):
        done = run_sonarcal(*args)
        assert done.returncode == 0, done.stderr
        assert "warning: beam width unknown" in done.stderr
        assert "30°" in done.stderr
    assert load_samples(samples).sensor.to_json()["field_of_view"] is None
    arrays, meta = read_npz(model, kind="model", max_version=99)
    assert meta["sensor"]["field_of_view"] is None
    negative = tmp_path / "negative.npz"
    write_npz(
        negative, arrays, {**meta, "sensor": {**meta["sensor"], "field_of_view": -0.5}}, force=False
    )
    for trained in (model, negative):
        for name in ("network", "cone", "range-sensor-layer", "tuned-cone"):
            grids = tmp_path / f"{trained.stem}-{name}.mcap"
            done = run_sonarcal(
                "convert", log, "--model", trained, "-o", grids, "--sensor-model", name
            )
            assert done.returncode == 0, done.stderr
            assert "Traceback" not in done.stderr
            assert "beam width unknown" in done.stderr
            assert grids.stat().st_size > 0


@pytest.mark.parametrize("fov", [0.0, -0.5, float("nan"), float("inf")])
def test_a_field_of_view_not_above_zero_is_unknown(fov: float) -> None:
    limits = SensorLimits.from_json({"min_range": 0.1, "max_range": 5.0, "field_of_view": fov})
    assert limits.to_json()["field_of_view"] is None
    assert limits.cone_width() == DEFAULT_FIELD_OF_VIEW
    assert limits.warnings()
    assert SensorLimits(0.1, 5.0, 0.5).warnings() == []
