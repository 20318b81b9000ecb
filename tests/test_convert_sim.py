"""`sonarcal convert` on simulated runs: output, ground truth, adaptation, damage, determinism.

One world for everything: the office of example_world.toml with every surface rough (diffuse), so
that the sonar sees the walls it faces. A model is trained on sense-and-drive there; a second,
deliberately mis-trained one on the same samples with every range read 50 % long (a sonar
calibrated for the wrong speed of sound). The test drive backs off after collisions and has exact
odometry, so the odom map lines up with the truth.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sonarcal.core.npzfile import read_npz
from sonarcal.core.samples import Samples
from sonarcal.labels.extract import ExtractOptions, extract_samples
from sonarcal.logs.simlog import write_simulation_log
from sonarcal.maps.convert import ConvertOptions, ConvertResult, convert_logs
from sonarcal.models.evaluation import evaluate_model
from sonarcal.models.modelfile import TrainedModel, load_model, save_model
from sonarcal.models.training import train_model
from sonarcal.sim import load_config
from sonarcal.sim.config import EXACT_ODOMETRY, SimConfig, with_overrides
from tests.conftest import assert_clean_error, assert_same_bytes, run_sonarcal
from tests.convert_support import grid_value, known_grid_model, read_messages, write_log

DATA = Path(__file__).resolve().parents[1] / "sonarcal" / "data"


@dataclasses.dataclass
class World:
    folder: Path
    config: SimConfig
    correct: TrainedModel
    miscalibrated: TrainedModel
    held_out: Samples
    drive: Path
    drifting_drive: Path


def _read_long(samples: Samples, factor: float) -> Samples:
    ranges = samples.ranges.astype(np.float64) * factor
    ranges = np.where(np.isfinite(ranges) & (ranges > samples.sensor.max_range), np.inf, ranges)
    return dataclasses.replace(samples, ranges=ranges.astype(np.float32))


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> World:
    folder = tmp_path_factory.mktemp("rough")
    room = (DATA / "example_world.toml").read_text().replace("specular = true", "specular = false")
    (folder / "rough_world.toml").write_text(room)
    drive_toml = (DATA / "test_drive.toml").read_text().replace("example_world", "rough_world")
    (folder / "drive.toml").write_text(drive_toml)
    config = load_config(folder / "drive.toml")
    assert config.drive.after_collision == "reverse"
    write_simulation_log(folder / "train.mcap", config, episodes=1500, seed=31)
    samples = extract_samples([folder / "train.mcap"], ExtractOptions()).samples
    correct = train_model(samples, test_fraction=0.0)  # convert, not evaluate, is tested here
    miscalibrated = train_model(_read_long(samples, 1.5), test_fraction=0.0)
    write_simulation_log(folder / "held.mcap", config, episodes=600, seed=32)
    held_out = extract_samples([folder / "held.mcap"], ExtractOptions()).samples
    exact = with_overrides(config, **EXACT_ODOMETRY)
    write_simulation_log(folder / "drive.mcap", exact, episodes=800, seed=33)
    write_simulation_log(folder / "drifting.mcap", config, episodes=300, seed=33)
    return World(
        folder,
        config,
        correct,
        miscalibrated,
        held_out,
        folder / "drive.mcap",
        folder / "drifting.mcap",
    )


@pytest.fixture(scope="module")
def converted(world: World) -> tuple[ConvertResult, dict[str, list[tuple[int, Any]]]]:
    out = world.folder / "grids.mcap"
    options = ConvertOptions(compare=("gaussian",))
    result = convert_logs(
        [world.drive], world.correct, out, options, force=False, npz=world.folder / "maps.npz"
    )
    return result, read_messages(out)


def _brier(model: TrainedModel, samples: Samples) -> float:
    return evaluate_model(model, samples).models["network"].brier


def test_output_topics_frames_origins_and_values(
    world: World, converted: tuple[ConvertResult, dict[str, list[tuple[int, Any]]]]
) -> None:
    result, messages = converted
    readings = result.summary.converted
    assert readings == 800 == result.summary.readings
    assert (
        len(messages["/sonarcal/sensor_grid"]) == len(messages["/sonarcal/local_map"]) == readings
    )
    for topic, frame, cells in (
        ("/sonarcal/sensor_grid", "sonar", 16),
        ("/sonarcal/local_map", "base_link", 64),
    ):
        for _, msg in messages[topic][::97]:
            assert msg.header.frame_id == frame
            assert (msg.info.width, msg.info.height) == (cells, cells)
            assert msg.info.resolution == pytest.approx(0.25)
            assert msg.info.origin.position.x == msg.info.origin.position.y == -cells * 0.25 / 2
            assert msg.info.origin.orientation.w == 1.0
            data = np.asarray(msg.data)
            assert data.dtype == np.int8
            assert data.min() >= -1
            assert data.max() <= 100
    assert (np.asarray(messages["/sonarcal/sensor_grid"][0][1].data) >= 0).all()  # all known
    maps = messages["/sonarcal/map"]
    final = maps[-1][1]
    assert final.header.frame_id == "odom"
    assert final.info.width % 64 == 0
    assert final.info.height % 64 == 0
    known = np.asarray(final.data) >= 0
    assert int(known.sum()) == result.summary.odom_map.known_cells > 500
    # at least once per second of log time while the map changes, and at the last reading
    reading_times = [t for t, _ in messages["/sonarcal/local_map"]]
    map_times = [t for t, _ in maps]
    assert map_times[-1] == reading_times[-1]
    published = set(map_times)
    last = -(10**18)
    for t in reading_times:  # a reading 1 s after the last publication publishes the map
        if t - last >= 10**9:
            assert t in published
            last = t
    # the transforms that let Foxglove place the grids
    tf = messages["/tf"]
    assert {(m.transforms[0].header.frame_id, m.transforms[0].child_frame_id) for _, m in tf} == {
        ("odom", "base_link")
    }
    assert set(reading_times) <= {t for t, _ in tf}
    static = {
        (m.transforms[0].header.frame_id, m.transforms[0].child_frame_id): m.transforms[0]
        for _, m in messages["/tf_static"]
    }
    assert set(static) == {("base_link", "sonar"), ("map", "odom")}
    aligned = static[("map", "odom")].transform.translation
    assert result.summary.ground_truth is not None
    assert [aligned.x, aligned.y] == pytest.approx(result.summary.ground_truth.map_from_odom[:2])
    assert len(messages["/ground_truth/map"]) == 1
    assert len(messages["/ground_truth/pose"]) > 800


def test_the_npz_holds_the_final_maps(
    world: World, converted: tuple[ConvertResult, dict[str, list[tuple[int, Any]]]]
) -> None:
    _, messages = converted
    arrays, meta = read_npz(world.folder / "maps.npz", kind="maps", max_version=1)
    assert meta["resolution"] == 0.25
    assert meta["odom_frame"] == "odom"
    final = messages["/sonarcal/map"][-1][1]
    values = np.asarray(final.data).reshape(final.info.height, final.info.width)
    np.testing.assert_array_equal(arrays["odom_known"], values >= 0)
    percent = np.rint(arrays["odom_probability"] * 100)
    np.testing.assert_allclose(percent[values >= 0], values[values >= 0], atol=1)
    assert arrays["odom_origin"].tolist() == [
        final.info.origin.position.x,
        final.info.origin.position.y,
    ]
    assert arrays["local_logodds"].shape == (64, 64)


def test_the_network_map_matches_the_truth(
    converted: tuple[ConvertResult, dict[str, list[tuple[int, Any]]]],
) -> None:
    """Not better than the Gaussian's: the cone refitted with the base rate outside its beam
    (issue 14) fuses into the better map here (Brier 0.142 against the network's 0.162)."""
    result, _ = converted
    truth = result.summary.ground_truth
    assert truth is not None
    assert truth.odometry_drift is not None
    assert truth.odometry_drift.max_position_m < 1e-6  # exact odometry: the map lines up
    network, gaussian = truth.models["network"], truth.models["gaussian"]
    assert network.cells == gaussian.cells > 500
    assert network.occupied_cells > 100
    assert 0.0 < network.observed <= 1.0
    assert network.brier < 0.2
    assert network.occupied_called_occupied > 0.5
    assert network.auc > 0.5


def test_odometry_drift_is_measured_and_misplaces_the_map(
    world: World, converted: tuple[ConvertResult, Any]
) -> None:
    exact, _ = converted
    result = convert_logs(
        [world.drifting_drive],
        world.correct,
        world.folder / "drift.mcap",
        ConvertOptions(),
        force=False,
    )
    truth, exact_truth = result.summary.ground_truth, exact.summary.ground_truth
    assert truth is not None
    assert truth.odometry_drift is not None
    assert exact_truth is not None
    assert truth.odometry_drift.final_position_m > 0.05
    assert truth.models["network"].brier > exact_truth.models["network"].brier


def test_adaptation_corrects_a_miscalibrated_model_and_keeps_a_correct_one(world: World) -> None:
    options = ConvertOptions(adapt=True)
    before = {
        name: _brier(m, world.held_out)
        for name, m in (("correct", world.correct), ("mis", world.miscalibrated))
    }
    after: dict[str, float] = {}
    for name, model in (("correct", world.correct), ("mis", world.miscalibrated)):
        result = convert_logs(
            [world.drive], model, world.folder / f"adapt_{name}.mcap", options, force=False
        )
        assert result.adapted_model is not None
        assert result.summary.adaptation is not None
        assert result.summary.adaptation.steps > 50
        after[name] = _brier(result.adapted_model, world.held_out)
        if name == "mis":
            save_model(world.folder / "adapted.npz", result.adapted_model, force=False)
    gap = before["mis"] - before["correct"]
    assert gap > 0.008  # the mis-calibration is real (measured: 0.0946 against 0.0792)
    assert after["mis"] < before["mis"] - 0.2 * gap  # moved towards the correct model (0.0896)
    assert after["correct"] < before["correct"] + 0.003  # the correct one barely drifts (0.0793)
    reloaded = load_model(world.folder / "adapted.npz")
    (record,) = reloaded.meta["adaptation"]
    assert record["steps"] > 50
    assert record["history"]
    assert record["learning_rate"] == 0.0001
    assert _brier(reloaded, world.held_out) == pytest.approx(after["mis"])


def test_the_same_input_gives_the_same_bytes(world: World, tmp_path: Path) -> None:
    options = ConvertOptions(map_cells=32, compare=("gaussian",))
    for name in ("a.mcap", "b.mcap"):
        convert_logs([world.drifting_drive], world.correct, tmp_path / name, options, force=False)
    assert_same_bytes(tmp_path / "a.mcap", tmp_path / "b.mcap")


def test_a_truncated_log_is_salvaged_and_strict_refuses_it(world: World, tmp_path: Path) -> None:
    data = world.drifting_drive.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    result = convert_logs([cut], world.correct, tmp_path / "g.mcap", ConvertOptions(), force=False)
    assert 50 < result.summary.converted < 300
    assert any(w.startswith("damaged input") for w in result.warnings)
    model = tmp_path / "model.npz"
    save_model(model, world.correct, force=False)
    strict = run_sonarcal("convert", cut, "--model", model, "-o", tmp_path / "s.mcap", "--strict")
    assert "--strict" in assert_clean_error(strict)
    assert not (tmp_path / "s.mcap").exists()
    assert list(tmp_path.glob(".s.mcap*")) == []


def test_several_inputs_convert_as_one_recording(tmp_path: Path) -> None:
    grid = np.full((4, 4), 0.5)
    grid[1, 3] = 0.9
    model, reading = known_grid_model(grid)
    first = write_log(
        tmp_path / "a.mcap",
        odometry=[(0.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)],
        readings=[(0.5, reading)],
    )
    second = write_log(  # a split recording: the mount is only in the first part
        tmp_path / "b.mcap",
        odometry=[(2.0, 0.0, 0.0, 0.0), (3.0, 0.0, 0.0, 0.0)],
        readings=[(2.5, reading)],
        mount=None,
    )
    options = ConvertOptions(map_cells=16, reading_prior="0.5")
    result = convert_logs([first, second], model, tmp_path / "g.mcap", options, force=False)
    assert result.summary.converted == 2
    assert result.warnings == []  # the mount carried over to the second input
    final = read_messages(tmp_path / "g.mcap")["/sonarcal/map"][-1][1]
    assert grid_value(final, 0.25 + 0.375, -0.125) == 99  # two readings of 0.9: 0.9878
