"""``simulate --ring``: every transducer at its mount, firing in the ring's order 40 ms apart at the
start of each episode; extract labels each transducer in its own frame as an independent
labelling of the simulator's own episodes does, and convert fuses every transducer."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Reader

from sonarcal.core import se2
from sonarcal.core.ring import pioneer3dx_front
from sonarcal.demo import data_file
from sonarcal.labels.extract import ExtractOptions, extract_samples
from sonarcal.labels.labelling import label_path
from sonarcal.logs.simlog import START_TIME_NS
from sonarcal.models.modelfile import load_model
from sonarcal.sim import default_config, run_simulation
from sonarcal.sim.config import with_overrides
from sonarcal.sim.files import load_world
from sonarcal.sim.firing import FIRING_PERIOD_S
from sonarcal.sim.mapping import run_mapping_drive
from tests.conftest import assert_clean_error, run_sonarcal
from tests.convert_support import read_messages

EPISODES = 30
FRONT = 8


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("simring") / "ring.mcap"
    result = run_sonarcal(
        "simulate", "-o", path, "--episodes", EPISODES, "--seed", 3, "--ring", "pioneer3dx-front"
    )
    assert result.returncode == 0, result.stderr
    return path


def test_each_transducer_publishes_on_its_topic_in_its_frame_in_firing_order(log: Path) -> None:
    messages = read_messages(log)
    ring = pioneer3dx_front()
    times = []
    for i in range(FRONT):
        readings = messages[f"/sonar/{i}"]
        assert len(readings) == EPISODES
        assert {m.header.frame_id for _, m in readings} == {f"sonar_{i}"}
        times.append([t for t, _ in readings])
    gaps = np.diff(np.array(times), axis=0) / 1e9  # (7, episodes): transducer i+1 after i
    np.testing.assert_allclose(gaps, FIRING_PERIOD_S, atol=2e-9)
    assert len(messages["/tf_static"]) == 1  # latched (depth 1): one message holds every mount
    mounts = {
        tf.child_frame_id: tf.transform for _, m in messages["/tf_static"] for tf in m.transforms
    }
    for i in range(FRONT):
        t = mounts[f"sonar_{i}"]
        yaw = float(se2.yaw_from_quaternion(0.0, 0.0, t.rotation.z, t.rotation.w))
        np.testing.assert_allclose([t.translation.x, t.translation.y, yaw], ring.poses[i])
    assert "/sonar/range" not in messages


def _independent(episodes: list[Any], e: int, j: int, grid: Any) -> np.ndarray:
    """Transducer ``j``'s labels of episode ``e`` from the simulator's episode itself: the
    odometry path from the reading to the contact or to the episode's end (where the robot rests
    until the transducer's next reading), in the transducer's frame at the reading."""
    ep = episodes[e]
    path = ep.pose_odom
    contact = None
    if ep.contact_time is not None:
        at = int(np.searchsorted(ep.motion_time, ep.contact_time))
        path = path[: at + 1]
        contact = se2.transform_points(path[-1], ep.contact_base)
    to_sensor = se2.invert(se2.compose(path[0], pioneer3dx_front().poses[j]))
    return label_path(
        se2.transform_points(to_sensor, path[:, :2]),
        None if contact is None else se2.transform_points(to_sensor, contact),
        grid,
    )


def test_extract_labels_each_transducer_as_the_simulators_episodes_do(log: Path) -> None:
    options = ExtractOptions(range_topic="/sonar/*")
    samples = extract_samples([log], options).samples
    episodes = list(
        run_simulation(default_config(), episodes=EPISODES, seed=3, ring=pioneer3dx_front().poses)
    )
    assert samples.transducer is not None
    assert len(samples) == EPISODES * FRONT
    starts = np.array([ep.motion_time[0] for ep in episodes])
    mismatched = hits = 0
    for k, index in enumerate(samples.transducer.tolist()):
        j = int(samples.transducers[index].number or 0)
        time_s = (round(float(samples.stamps[k]) * 1e9) - START_TIME_NS) / 1e9
        e = int(np.searchsorted(starts, time_s - 1e-6))  # the reading ends the pause it is in
        assert episodes[e].ring_times is not None
        assert time_s == pytest.approx(episodes[e].ring_times[j], abs=1e-6)
        want = _independent(episodes, e, j, samples.grid)
        mismatched += not np.array_equal(samples.labels[k], want)
        hits += bool((want == 1).any())
    assert hits > EPISODES  # several transducers' samples end in each bump
    assert mismatched == 0


def test_convert_fuses_every_simulated_transducer(log: Path, tmp_path: Path) -> None:
    samples, model = tmp_path / "s.npz", tmp_path / "m.npz"
    for args in (
        ("extract", log, "-o", samples, "--range-topic", "/sonar/*"),
        ("train", samples, "-o", model, "--hidden", "8"),
    ):
        result = run_sonarcal(*args)
        assert result.returncode == 0, result.stderr
    # the pooled model's policy, as train says it: fused at temper 1/t
    assert f"temper {1 / FRONT:g} ({FRONT} transducers pooled)" in " ".join(result.stdout.split())
    fusion = load_model(model).fusion
    assert fusion is not None
    assert fusion.temper == 1 / FRONT
    result = run_sonarcal(
        "convert", log, "--model", model, "-o", tmp_path / "g.mcap", "--range-topic", "/sonar/*",
        "--json",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["sensors"] == {f"sonar_{i}": EPISODES for i in range(FRONT)}


def test_train_per_sensor_writes_one_model_per_transducer_that_convert_routes(
    log: Path, tmp_path: Path
) -> None:
    samples, model = tmp_path / "s.npz", tmp_path / "ring.npz"
    result = run_sonarcal("extract", log, "-o", samples, "--range-topic", "/sonar/*")
    assert result.returncode == 0, result.stderr
    result = run_sonarcal("train", samples, "-o", model, "--hidden", "8", "--per-sensor", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)["models"]
    frames = [f"sonar_{i}" for i in range(FRONT)]
    assert [m["transducer"] for m in summary] == frames
    assert all(m["n_samples"] == EPISODES for m in summary)  # each its own transducer's
    assert all(m["fusion"]["temper"] == 1.0 and m["transducers"] == 1 for m in summary)
    files = [tmp_path / f"ring.{f}.npz" for f in frames]
    for path, frame in zip(files, frames, strict=True):
        served = load_model(path).meta["transducers"]
        assert [t["frame"] for t in served] == [frame]
    shown = run_sonarcal("info", files[3])
    assert "1 transducer: sonar_3" in shown.stdout
    scored = run_sonarcal("evaluate", files[3], samples, "--json")  # on its own samples only
    assert json.loads(scored.stdout)["n_samples"] == EPISODES
    assert f"serves sonar_3: scored on the {EPISODES} of the {EPISODES * FRONT} samples" in (
        scored.stderr
    )
    drawn = run_sonarcal("plot", files[3], "--samples", samples, "-o", tmp_path / "r.png", "--json")
    assert drawn.returncode == 0, drawn.stderr  # the reliability figure scores the same samples
    assert "serves sonar_3: scored on the" in json.loads(drawn.stdout)["notes"][0]
    pooled = tmp_path / "pooled.npz"
    assert run_sonarcal("train", samples, "-o", pooled, "--hidden", "8").returncode == 0
    everyone = run_sonarcal("evaluate", pooled, samples, "--json")  # a pooled model serves all
    assert json.loads(everyone.stdout)["n_samples"] == EPISODES * FRONT
    assert "serves" not in everyone.stderr
    assert not model.exists()
    again = run_sonarcal("train", samples, "-o", model, "--per-sensor")
    assert "exists" in assert_clean_error(again)  # nothing overwritten
    model.write_bytes(b"a file of the user's")  # never written by --per-sensor: not in the way
    for path in files:
        path.unlink()
    elsewhere = run_sonarcal("train", samples, "-o", model, "--per-sensor")
    assert elsewhere.returncode == 0, elsewhere.stderr
    assert model.read_bytes() == b"a file of the user's"
    models = [arg for path in files for arg in ("--model", path)]
    out = tmp_path / "g.mcap"
    result = run_sonarcal("convert", log, *models, "-o", out, "--range-topic", "/sonar/*", "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["sensors"] == dict.fromkeys(frames, EPISODES)
    partial = run_sonarcal(
        "convert", log, *models[:4], "-o", tmp_path / "p.mcap", "--range-topic", "/sonar/*"
    )
    assert "no --model serves transducer sonar_2" in assert_clean_error(partial)
    assert not (tmp_path / "p.mcap").exists()


def test_halves_of_a_ring_do_not_weigh_twice_and_overlapping_parts_do(
    log: Path, tmp_path: Path
) -> None:
    parts = {"front": "/sonar/[0-3]", "back": "/sonar/[4-7]", "middle": "/sonar/[3-4]"}
    for name, topics in parts.items():
        made = run_sonarcal("extract", log, "-o", tmp_path / f"{name}.npz", "--range-topic", topics)
        assert made.returncode == 0, made.stderr
    halves = run_sonarcal(
        "train", tmp_path / "front.npz", tmp_path / "back.npz", "-o", tmp_path / "h.npz"
    )
    assert halves.returncode == 0, halves.stderr
    assert "weigh twice" not in halves.stderr
    overlap = run_sonarcal(
        "train", tmp_path / "front.npz", tmp_path / "middle.npz", "-o", tmp_path / "o.npz"
    )
    assert f"{tmp_path / 'front.npz'} and {tmp_path / 'middle.npz'} hold samples of one log" in (
        overlap.stderr
    )


def test_a_mapping_drive_fires_the_ring_in_turn_at_25_hz_on_the_one_sonars_path() -> None:
    cfg = with_overrides(default_config(), **{"mapping.duration": 6.0})
    world = load_world(data_file("demo_world.toml"))
    mounts = pioneer3dx_front().poses
    single = list(run_mapping_drive(cfg, seed=5, world=world))
    ring = list(run_mapping_drive(cfg, seed=5, world=world, ring=mounts))
    assert len(ring) == len(single) == 60  # one episode a control step, the same path
    for a, b in zip(single, ring, strict=True):
        np.testing.assert_array_equal(a.pose_true, b.pose_true)
        assert b.ring_times is not None
        assert b.ring_fired is not None
        assert b.ring_times[0] >= b.motion_time[0]
    times = np.concatenate([e.ring_times for e in ring])
    fired = np.concatenate([e.ring_fired for e in ring])
    assert times.shape == (150,)  # 6 s at 25 Hz
    np.testing.assert_allclose(np.diff(times), FIRING_PERIOD_S, atol=1e-9)
    np.testing.assert_array_equal(fired, np.arange(150) % FRONT)
    # a firing at a step's start is made from the step's pose, at the transducer's mount
    for e in ring:
        if abs(e.ring_times[0] - e.motion_time[0]) < 1e-9:
            mount = mounts[e.ring_fired[0]]
            np.testing.assert_allclose(
                e.sensor_pose_true, se2.compose(e.pose_true[0], mount), atol=1e-9
            )


def test_simulate_maps_with_a_ring_and_convert_fuses_every_transducer(
    tmp_path: Path, log: Path
) -> None:
    drive, samples, model = tmp_path / "d.mcap", tmp_path / "s.npz", tmp_path / "m.npz"
    for args in (
        ("simulate", "-o", drive, "--mapping", "8", "--ring", "pioneer3dx-front"),
        ("extract", log, "-o", samples, "--range-topic", "/sonar/*"),
        ("train", samples, "-o", model, "--hidden", "8"),
    ):
        result = run_sonarcal(*args)
        assert result.returncode == 0, result.stderr
    result = run_sonarcal(
        "convert", drive, "--model", model, "-o", tmp_path / "g.mcap", "--range-topic", "/sonar/*",
        "--json",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["sensors"] == {f"sonar_{i}": 25 for i in range(FRONT)}  # 8 s at 25 Hz


def test_a_rosaria_bag_of_the_same_run_extracts_to_the_same_samples(
    log: Path, tmp_path: Path
) -> None:
    """``--format ros1-pointcloud``: the same seed's ring, as RosAria would record it."""
    bag = tmp_path / "ring.bag"
    result = _simulate_bag(bag, "pioneer3dx-front", "--json")
    assert result.returncode == 0, result.stderr
    with Reader(bag) as reader:  # rosbags reads it back as a ROS 1 bag
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert reader.connections[0].msgdef  # definitions stored in the bag
    assert counts["/RosAria/sonar"] == EPISODES  # one cloud per ring cycle
    assert counts["/RosAria/pose"] == counts["/tf"] > EPISODES
    assert json.loads(result.stdout)["messages"] == sum(counts.values())
    from_bag = extract_samples(
        [bag],
        ExtractOptions(
            range_topic="/RosAria/sonar",
            odom_topic="/RosAria/pose",
            contact_topic="/bumper",
            ring="pioneer3dx-front",
        ),
    ).samples
    from_mcap = extract_samples(
        [log], ExtractOptions(range_topic="/sonar/*", contact_topic="/bumper/contact")
    ).samples
    # a RosAria cloud cannot say "too close": those readings sit at the ring's minimum range,
    # and the one that float32 rounds below it is dropped as outside the limits
    close = from_mcap.ranges == -np.inf
    at_minimum = from_bag.ranges <= 0.1 + 1e-3
    assert close.sum() >= at_minimum.sum() >= close.sum() - 1
    bag_kept, mcap_kept = ~at_minimum, ~close
    bag_labels, mcap_labels = from_bag.labels[bag_kept], from_mcap.labels[mcap_kept]
    assert bag_labels.shape == mcap_labels.shape
    # the cloud stamps every point at the ring cycle's end (≤ 0.28 s after its transducer fired),
    # which may move a sample's start across a bump: a few samples only
    differ = np.any(bag_labels != mcap_labels, axis=(1, 2))
    assert differ.sum() <= 0.02 * differ.size
    assert [t.frame for t in from_bag.transducers] == [t.frame for t in from_mcap.transducers]
    bag_ranges, mcap_ranges = from_bag.ranges[bag_kept], from_mcap.ranges[mcap_kept]
    both = np.isfinite(bag_ranges) & np.isfinite(mcap_ranges)
    np.testing.assert_allclose(bag_ranges[both], mcap_ranges[both], atol=1e-4)
    # ARIA's 5 m is no echo: only readings within a millimetre of it may turn into +inf
    turned = np.isinf(bag_ranges) & ~np.isinf(mcap_ranges)
    assert np.all(mcap_ranges[turned] >= 5.0 - 1e-3)


def test_a_bag_format_needs_a_ring_and_a_known_name(tmp_path: Path) -> None:
    out = tmp_path / "x.bag"
    alone = run_sonarcal("simulate", "-o", out, "--episodes", 3, "--format", "ros1-pointcloud")
    assert alone.returncode == 2  # usage errors, naming the flag
    assert "Invalid value for --format: ros1-pointcloud writes a sonar ring's bag: give --ring" in (
        alone.stderr
    )
    odd = run_sonarcal("simulate", "-o", out, "--episodes", 3, "--format", "rosbag3")
    assert odd.returncode == 2
    assert "Invalid value for --format: 'rosbag3' is not one of mcap, ros1-pointcloud" in odd.stderr
    for flag, value, told in (
        ("--odom-rate", "0", "must be in [0.01, 1000], got 0.0"),
        ("--world-every", "0", "must be >= 1, got 0"),
        ("--segments", "0", "must be in [1, 1000], got 0"),
    ):
        bad = run_sonarcal("simulate", "-o", out, "--episodes", 3, flag, value)
        assert bad.returncode == 2
        assert f"Invalid value for {flag}: {told}" in bad.stderr
    assert not out.exists()


def test_a_ring_file_with_bumpers_gives_the_bag_a_bumper_state_that_extract_reads(
    tmp_path: Path,
) -> None:
    """The simulated bag's BumperState presses the segment nearest each bump; extract with it as
    the contact topic finds the bumps /bumper gives (placed on the perimeter by segment)."""
    rows = ", ".join(f"[{x:.3f}, {y:.3f}, {h:.1f}]" for x, y, h in _front_rows())
    ring = tmp_path / "front.toml"
    ring.write_text(
        "field_of_view_deg = 30.0\nmin_range = 0.1\nmax_range = 5.0\n"
        f"transducers = [{rows}]\n[bumpers]\nfront_bumpers = [60, 30, 0, -30, -60]\n"
    )
    bag = tmp_path / "bumpers.bag"
    made = _simulate_bag(bag, str(ring))
    assert made.returncode == 0, made.stderr
    assert (  # a ring file's limits are not what the simulated transducers take: said
        "warning: the ring file gives min_range 0.1 m (the simulated sonar's 0.15 m): the "
        "transducers simulate the config's [sonar] limits and cone, not the ring file's"
    ) in made.stderr

    def extracted(contact: str) -> Any:
        options = ExtractOptions(
            range_topic="/RosAria/sonar",
            odom_topic="/RosAria/pose",
            contact_topic=contact,
            ring=str(ring),
        )
        return extract_samples([bag], options)

    by_point, by_segment = extracted("/bumper"), extracted("/RosAria/bumper_state")
    assert len(by_segment.samples) == len(by_point.samples)
    # the same bumps; a segment's bearing puts the hit on the perimeter where the simulator's
    # contact point may lie beside it, so a few hit cells fall elsewhere (in or off the grid)
    hit = (by_segment.samples.labels == 1).any(axis=(1, 2))
    agree = hit == (by_point.samples.labels == 1).any(axis=(1, 2))
    assert hit.sum() > 0.3 * hit.size
    assert agree.mean() > 0.97
    # and mostly in the same cell (84 % here; with the segments' order mirrored, 24 %)
    same_cells = np.all(
        (by_segment.samples.labels == 1) == (by_point.samples.labels == 1), axis=(1, 2)
    )
    assert same_cells[hit].mean() > 0.7


def _front_rows() -> list[tuple[float, float, float]]:
    """The front ring's transducers as ring-file rows: x m, y m, heading degrees."""
    front = pioneer3dx_front()
    return [(x, y, float(np.degrees(h))) for x, y, h in front.poses.tolist()]


def _simulate_bag(bag: Path, ring: str, *flags: str) -> Any:
    """``simulate --format ros1-pointcloud`` of the module's run (seed 3) with ``ring``."""
    return run_sonarcal(
        "simulate",
        "-o",
        bag,
        "--episodes",
        EPISODES,
        "--seed",
        3,
        "--ring",
        ring,
        "--format",
        "ros1-pointcloud",
        *flags,
    )
