"""Converting a ring: every transducer's readings fused into the same maps, each at its own mount,
its sensor grids in its own frame, and the mounts no transform gave published on ``/tf_static``."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sonarcal.core.npzfile import read_npz
from sonarcal.core.ring import pioneer3dx, pioneer3dx_front
from sonarcal.errors import InputError, LogError
from sonarcal.logs.ranginglog import write_ranging_log
from sonarcal.logs.topics import RING_RANGE_GLOB
from sonarcal.maps.convert import ConvertOptions, convert_logs
from sonarcal.maps.fusion import LOGODDS_LIMIT
from sonarcal.maps.serving import ModelSet
from sonarcal.models.modelfile import TrainedModel
from sonarcal.report.info import LogDescription, describe
from sonarcal.sim import load_config
from tests.conftest import assert_clean_error, run_sonarcal
from tests.convert_support import known_grid_model, read_messages
from tests.ring_logs import FRONT, READ_TIMES_S, write_ros2_ring, write_rosaria_bag

TEST_DRIVE = Path(__file__).resolve().parents[1] / "sonarcal" / "data" / "test_drive.toml"
BAG_TOPICS = ("--range-topic", "/RosAria/sonar", "--odom-topic", "/RosAria/pose")


@pytest.fixture(scope="module")
def ring(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The scripted front-ring drive as a ROS 2 log and a RosAria bag, and a model trained on
    the ROS 2 log's samples."""
    folder = tmp_path_factory.mktemp("ringmaps")
    ros2 = write_ros2_ring(folder / "ros2")
    samples, model = folder / "ring.npz", folder / "model.npz"
    for args in (
        ("extract", ros2, "-o", samples, "--range-topic", "/sonar/*", "--contact-topic", "/bumper"),
        ("train", samples, "-o", model, "--hidden", "8"),
    ):
        result = run_sonarcal(*args)
        assert result.returncode == 0, result.stderr
    return {"ros2": ros2, "bag": write_rosaria_bag(folder / "pioneer.bag"), "model": model}


def test_convert_of_a_rosaria_bag_fuses_every_transducer(
    ring: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "grids.mcap"
    result = run_sonarcal(
        "convert", ring["bag"], "--model", ring["model"], "-o", out, *BAG_TOPICS,
        "--ring", "pioneer3dx", "--json",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    frames = [f"sonar_{i}" for i in range(FRONT)]
    assert summary["sensors"] == {f: len(READ_TIMES_S) for f in frames}  # rear 8: no readings
    assert summary["converted"] == FRONT * len(READ_TIMES_S)
    messages = read_messages(out)
    grids = messages["/sonarcal/sensor_grid"]
    assert sorted({m.header.frame_id for _, m in grids}) == sorted(frames)
    assert len(grids) == summary["converted"]
    placed = {
        t.child_frame_id: (t.header.frame_id, t.transform)
        for _, msg in messages["/tf_static"]
        for t in msg.transforms
    }
    assert set(placed) == set(frames)  # the ring's mounts, for Foxglove to place the grids
    poses = pioneer3dx().poses
    for i, frame in enumerate(frames):
        parent, transform = placed[frame]
        assert parent == "base_link"
        heading = 2 * math.atan2(transform.rotation.z, transform.rotation.w)
        np.testing.assert_allclose(
            [transform.translation.x, transform.translation.y, heading], poses[i], atol=1e-9
        )


def _model(free: float = 0.35, occupied: float = 0.9) -> TrainedModel:
    """A model of known grids: cells ahead of the sensor ``occupied``, the rest ``free``."""
    grid = np.full((8, 8), free)
    grid[3:5, 6:] = occupied
    return known_grid_model(grid)[0]


def _maps(
    paths: list[Path], model: TrainedModel | ModelSet, out: Path, **options: object
) -> np.ndarray:
    """The odom map's log-odds of converting ``paths``, on a lattice anchored at the world's
    origin (rows, columns offset so maps of different extents compare)."""
    convert_logs(
        paths,
        model,
        out / "g.mcap",
        ConvertOptions(**options),  # type: ignore[arg-type]
        force=True,
        npz=out / "m.npz",
    )
    arrays, _ = read_npz(out / "m.npz", kind="maps", max_version=1)
    lo, origin = arrays["odom_logodds"], arrays["odom_origin"]
    first = model.first if isinstance(model, ModelSet) else model
    shift = np.round(origin / first.grid.resolution).astype(int) + 200
    canvas = np.zeros((400, 400))
    canvas[shift[1] : shift[1] + lo.shape[0], shift[0] : shift[0] + lo.shape[1]] = lo
    return canvas


def test_the_bag_maps_as_the_ros2_log_of_one_range_topic_per_transducer(
    ring: dict[str, Path], tmp_path: Path
) -> None:
    model = _model()
    from_tf = _maps([ring["ros2"]], model, tmp_path, range_topic="/sonar/*")
    from_ring = _maps(
        [ring["bag"]],
        model,
        tmp_path,
        range_topic="/RosAria/sonar_pointcloud2",
        odom_topic="/RosAria/pose",
        ring="pioneer3dx-front",
    )
    assert np.count_nonzero(from_tf) > 100
    np.testing.assert_allclose(from_ring, from_tf, atol=1e-4)  # float32 points


def test_a_ring_map_is_the_sum_of_its_transducers_maps(
    ring: dict[str, Path], tmp_path: Path
) -> None:
    """Plain fusion against 0.5 adds every reading's log-odds: the ring's map must be the sum of
    the maps of its transducers converted one at a time (a weak model keeps the sums inside the
    map's clamp, which would make the order matter)."""
    model = _model(free=0.499, occupied=0.503)
    plain = {"fusion": "plain", "reading_prior": "0.5"}
    whole = _maps([ring["ros2"]], model, tmp_path, range_topic="/sonar/*", **plain)
    parts = [
        _maps([ring["ros2"]], model, tmp_path, range_topic=f"/sonar/{i}", **plain)
        for i in range(FRONT)
    ]
    assert all(np.count_nonzero(p) > 10 for p in parts)  # each transducer maps something
    assert np.abs(whole).max() < LOGODDS_LIMIT
    np.testing.assert_allclose(whole, np.sum(parts, axis=0), atol=1e-6)


def _serving(model: TrainedModel, *frames: str) -> TrainedModel:
    table = [{"frame": f, "number": None, "mount": [0.0, 0.0, 0.0]} for f in frames]
    return replace(model, meta={**model.meta, "transducers": table})


def test_per_transducer_models_each_convert_their_own_transducers_readings(
    ring: dict[str, Path], tmp_path: Path
) -> None:
    """With one model per transducer, the ring's map is the sum of each transducer's map made
    with its own model alone (plain fusion adds every reading's log-odds)."""
    plain = {"fusion": "plain", "reading_prior": "0.5", "range_topic": "/sonar/*"}
    weak = [_model(free=0.499, occupied=0.503), _model(free=0.4985, occupied=0.501)]
    models = [_serving(weak[i % 2], f"sonar_{i}") for i in range(FRONT)]
    routed = _maps(
        [ring["ros2"]], ModelSet.of(models, [str(i) for i in range(FRONT)]), tmp_path, **plain
    )
    parts = [
        _maps([ring["ros2"]], models[i], tmp_path, **{**plain, "range_topic": f"/sonar/{i}"})
        for i in range(FRONT)
    ]
    np.testing.assert_allclose(routed, np.sum(parts, axis=0), atol=1e-6)
    one_model = _maps([ring["ros2"]], weak[0], tmp_path, **plain)
    assert np.abs(routed - one_model).max() > 1e-3  # the odd transducers' model counted


def test_several_models_must_serve_distinct_named_transducers() -> None:
    model = _model()
    with pytest.raises(InputError, match="served by both"):
        ModelSet.of([_serving(model, "sonar_0"), _serving(model, "sonar_0")], ["a", "b"])
    with pytest.raises(InputError, match="names no transducer"):
        ModelSet.of([_serving(model, "sonar_0"), model], ["a", "b"])
    routed = ModelSet.of([_serving(model, "sonar_0"), _serving(model, "sonar_1")], ["a", "b"])
    np.testing.assert_array_equal(
        routed.route(np.array([1, 0, 1]), ["sonar_0", "sonar_1"]), [1, 0, 1]
    )
    with pytest.raises(LogError, match="no --model serves transducer sonar_2"):
        routed.route(np.array([0, 1]), ["sonar_0", "sonar_2"])


def test_a_bad_ring_is_one_clean_error(ring: dict[str, Path], tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("field_of_view_deg = 30.0\nmin_range = 0.1\nmax_range = 5.0\n")
    result = run_sonarcal(
        "convert", ring["bag"], "--model", ring["model"], "-o", tmp_path / "g.mcap",
        *BAG_TOPICS, "--ring", str(bad),
    )  # fmt: skip
    assert "missing key transducers" in assert_clean_error(result)
    assert not (tmp_path / "g.mcap").exists()


def test_a_simulated_ring_ranging_log_maps_with_every_transducer(tmp_path: Path) -> None:
    """The ranging log of the convert benchmark, ranged by the front ring in turn: as many
    readings as the single sonar's, every transducer at its mount, every one fused."""
    config = load_config(TEST_DRIVE)
    single = write_ranging_log(tmp_path / "single.mcap", config, episodes=4, seed=1)
    log = tmp_path / "ring.mcap"
    readings = write_ranging_log(log, config, episodes=4, seed=1, ring=pioneer3dx_front())
    assert readings == single
    info = describe(log)
    assert isinstance(info, LogDescription)
    placed = {t.frame_id: t for t in info.transducers}
    assert sorted(placed) == sorted(f"sonar_{i}" for i in range(FRONT))
    for i in range(FRONT):
        t = placed[f"sonar_{i}"]
        assert t.topic == f"/sonar/{i}"
        assert t.pose_from == "tf"
        assert t.pose is not None
        np.testing.assert_allclose(
            [t.pose.x, t.pose.y, t.pose.heading], pioneer3dx().poses[i], atol=1e-12
        )
        assert abs(t.readings - readings / FRONT) <= 1  # fired in turn
    options = ConvertOptions(range_topic=RING_RANGE_GLOB, fusion="plain")
    summary = convert_logs([log], _model(), tmp_path / "g.mcap", options, force=False).summary
    assert summary.sensors == {f: placed[f].readings for f in placed}
    assert summary.converted == readings
