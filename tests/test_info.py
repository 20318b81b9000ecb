"""`sonarcal info`: the kind of a file from its bytes, and counts that agree with what made it."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sonarcal.core.samples import Samples, load_samples, save_samples
from sonarcal.core.trainstats import load_stats
from sonarcal.errors import InputError
from sonarcal.logs.simlog import write_simulation_log
from sonarcal.models.modelfile import load_model, save_model
from sonarcal.models.synthetic import synthetic_samples
from sonarcal.models.training import train_model
from sonarcal.report.description import TransformEntry
from sonarcal.report.info import (
    LogDescription,
    MapsDescription,
    ModelDescription,
    SamplesDescription,
    StatsDescription,
    _range_topic_args,
    describe,
    detect_kind,
)
from sonarcal.sim.config import default_config, with_overrides
from tests.conftest import run_sonarcal


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    folder = tmp_path_factory.mktemp("info")
    paths: dict[str, Any] = {"log": folder / "sim.mcap"}
    cfg = with_overrides(default_config(), **{"world.world_every": 30})
    paths["summary"] = write_simulation_log(paths["log"], cfg, episodes=60, seed=5)
    samples = synthetic_samples(500, rng=np.random.default_rng(0))
    paths["samples"] = folder / "samples.npz"
    save_samples(paths["samples"], samples, meta={"sources": [{"path": "x.mcap"}]}, force=False)
    paths["model"] = folder / "model.npz"
    save_model(paths["model"], train_model(samples, seed=0, epochs=3), force=False)
    paths["samples_object"] = samples
    return paths


def _log(path: Path) -> LogDescription:
    info = describe(path)
    assert isinstance(info, LogDescription)
    return info


def test_a_simulated_log_counts_what_simulate_wrote(files: dict[str, Any]) -> None:
    info = _log(files["log"])
    summary = files["summary"]
    assert info.kind == detect_kind(files["log"]) == "log"
    counts = {t.topic: t.count for t in info.topics}
    assert counts["/sonar/range"] == 60
    assert counts["/bumper/contact"] == summary.collisions
    assert counts["/ground_truth/map"] == summary.worlds == 2
    assert sum(counts.values()) == summary.messages
    assert info.duration_s == pytest.approx(summary.duration_s, abs=0.2)
    (sensor,) = info.sensors
    assert (sensor.frame_id, sensor.min_range, sensor.max_range) == ("sonar", 0.15, 5.0)
    assert sensor.readings == sensor.valid + sensor.no_echo == 60
    assert sensor.no_echo == summary.no_echo
    assert info.tf_static == (
        TransformEntry(parent="base_link", child="sonar", x=0.0, y=0.0, z=0.0, yaw=0.0),
    )
    assert info.odometry[0].child_frame_id == "base_link"
    assert [m.topic for m in info.maps] == ["/ground_truth/map"]
    last = info.maps[0].last
    assert last is not None
    assert last.resolution == 0.05
    assert info.simulated is not None
    assert info.simulated.fields["episodes"] == 60
    assert info.simulated.fields["seed"] == 5
    assert not info.damage.found
    assert info.extract_command == f"sonarcal extract {files['log']} -o samples.npz"


def test_the_extract_command_reads_every_transducer(tmp_path: Path) -> None:
    """A ring's eight topics used to be suggested as the first alone (1/8 of the data)."""
    for ring, fmt, expected in (
        ("pioneer3dx-front", "mcap", "--range-topic '/sonar/*'"),
        ("pioneer3dx", "ros1-pointcloud",
         "--range-topic /RosAria/sonar --odom-topic /RosAria/pose --contact-topic /bumper"),
    ):  # fmt: skip
        log = tmp_path / f"{ring}.{'bag' if fmt.startswith('ros1') else 'mcap'}"
        made = run_sonarcal("simulate", "-o", log, "--episodes", 3, "--ring", ring, "--format", fmt)
        assert made.returncode == 0, made.stderr
        assert _log(log).extract_command == f"sonarcal extract {log} -o samples.npz {expected}"
    assert _range_topic_args(["/sonar/front", "/left/sonar"], ["/sonar/front", "/left/sonar"]) == [
        "--range-topic", "/sonar/front", "--range-topic", "/left/sonar",
    ]  # fmt: skip
    assert _range_topic_args(["/s/a", "/s/b"], ["/s/a", "/s/b", "/s/info"]) == [
        "--range-topic", "/s/a", "--range-topic", "/s/b",
    ]  # fmt: skip


def test_info_json_prints_the_descriptions_to_json(files: dict[str, Any]) -> None:
    info = _log(files["log"])
    result = run_sonarcal("info", files["log"], "--json")
    assert result.returncode == 0, result.stderr
    data = info.to_json()
    assert json.loads(result.stdout) == json.loads(json.dumps(data))
    assert list(data)[:3] == ["kind", "path", "files"]
    assert data["tf_static"] == [
        {"parent": "base_link", "child": "sonar", "x": 0.0, "y": 0.0, "z": 0.0, "yaw": 0.0}
    ]
    largest = info.maps[0].largest
    assert data["maps"][0]["largest"] == {"width": largest.width, "height": largest.height}
    assert list(data["damage"]) == [
        "found", "chunks_lost", "messages_lost", "messages_lost_by_topic", "bytes_unread", "notes",
    ]  # fmt: skip
    assert data["simulated"]["episodes"] == 60
    assert "config_error" not in data["simulated"]


def test_a_cut_log_reports_its_damage(files: dict[str, Any], tmp_path: Path) -> None:
    data = files["log"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    info = _log(cut)
    assert info.damage.found
    assert info.damage.chunks_lost >= 1
    assert "cut.mcap" in info.damage.notes[0]
    readings = {t.topic: t.count for t in info.topics}["/sonar/range"]
    assert 0 < readings < 60
    result = run_sonarcal("info", cut)
    assert result.returncode == 0, result.stderr
    assert "damage: " in result.stdout
    assert "warning: cut.mcap: file ends at byte" in result.stderr


def test_a_folder_of_mcap_files_is_a_log(files: dict[str, Any], tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    shutil.copy(files["log"], bag / "bag_0.mcap")
    info = _log(bag)
    assert info.kind == "log"
    assert info.files == (str(bag / "bag_0.mcap"),)
    assert any("metadata.yaml" in note for note in info.damage.notes)


def test_samples_counts_and_label_statistics(files: dict[str, Any]) -> None:
    info = describe(files["samples"])
    samples = files["samples_object"]
    assert isinstance(info, SamplesDescription)
    assert info.kind == "samples"
    assert info.samples == 500
    assert info.labels.free == int((samples.labels == 0).sum())
    assert info.labels.hit == int((samples.labels == 1).sum())
    total = info.labels.free + info.labels.hit + info.labels.unknown
    assert total == samples.labels.size
    assert info.no_echo == int(np.isposinf(samples.ranges).sum())
    assert sum(b.samples for b in info.per_range_bin) == 500
    assert sum(b.hit for b in info.per_range_bin) == info.labels.hit
    assert info.sources == [{"path": "x.mcap"}]
    data = info.to_json()
    assert (data["kind"], data["grid"], data["labels"]["free"]) == (
        "samples",
        samples.grid.to_json(),
        info.labels.free,
    )


def test_model_hyper_parameters_and_scores(
    files: dict[str, Any], invoke: Callable[..., Any]
) -> None:
    result = invoke("info", files["model"], "--json")
    assert result.exit_code == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["kind"] == "model"
    assert info["hyper_parameters"]["hidden"] == 20
    assert info["training_data"]["samples"] == 500
    assert info["training_data"]["training_samples"] == 320
    assert info["training_data"]["test_samples"] == 100
    scores = info["scores"]["test"]
    assert scores["network"]["brier"] < scores["prior"]["brier"] == 0.25
    model = describe(files["model"])
    assert isinstance(model, ModelDescription)
    assert info == json.loads(json.dumps(model.to_json()))
    assert model.training_data.training_samples == 320
    text = invoke("info", files["model"]).stdout
    assert "20 hidden units, fast optimiser" in text
    assert "test scores (lower is better)" in text
    assert text.index("network") < text.index("prior")
    trained = load_model(files["model"])
    adapted = replace(trained, meta={**trained.meta, "adaptation": [{"readings": 20}]})
    save_model(files["model"].with_name("adapted.npz"), adapted, force=True)
    text = invoke("info", files["model"].with_name("adapted.npz")).stdout
    assert "test scores (before the run-time adaptation)" in text


def test_what_is_not_a_sonarcal_file_is_refused(tmp_path: Path, invoke: Callable[..., Any]) -> None:
    plain = tmp_path / "plain.npz"
    np.savez(plain, a=np.arange(3))
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    for path, message in (
        (plain, "is not a sonarcal file \\(no 'meta' entry\\)"),
        (text, "is not a log, samples, statistics, model, maps or grids file"),
        (tmp_path / "missing.mcap", "does not exist"),
    ):
        with pytest.raises(InputError, match=message):
            detect_kind(path)
        result = invoke("info", path)
        assert result.exit_code == 1
        assert result.stderr.startswith("error: ")


def test_a_malformed_simulator_config_is_reported(files: dict[str, Any], tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap.writer import Writer

    copy = tmp_path / "broken-config.mcap"
    with files["log"].open("rb") as source, copy.open("wb") as out:
        reader = make_reader(source)
        writer = Writer(out)
        writer.start("ros2", "tests")
        ids: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            if channel.id not in ids:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, sid
                )
            writer.add_message(ids[channel.id], message.log_time, message.data, message.log_time)
        source.seek(0)
        for record in make_reader(source).iter_metadata():
            metadata = dict(record.metadata)
            if record.name == "sonarcal":
                metadata["config"] = '{"robot": {"speed": 0.3'  # cut short
            writer.add_metadata(record.name, metadata)
        writer.finish()
    simulated = _log(files["log"]).simulated
    assert simulated is not None
    assert simulated.config_error is None
    broken = _log(copy).simulated
    assert broken is not None
    assert broken.config_error is not None
    assert "is not a JSON object" in broken.config_error
    result = run_sonarcal("info", copy)
    assert result.returncode == 0, result.stderr
    assert (
        "warning: the simulator config stored in the log's 'sonarcal' metadata is not a JSON"
        in (result.stderr.replace("\n", " "))
    )


def test_a_samples_file_of_no_samples_is_described(files: dict[str, Any], tmp_path: Path) -> None:
    full = files["samples_object"]
    empty = tmp_path / "empty.npz"
    none = Samples(full.ranges[:0], full.labels[:0], full.stamps[:0], full.grid, full.sensor)
    save_samples(empty, none, meta={"sources": [{"path": "x.mcap"}]}, force=False)
    info = describe(empty)
    assert isinstance(info, SamplesDescription)
    assert (info.samples, info.samples_with_hit, info.ranges_m) == (0, 0, None)
    assert (info.labels.free, info.labels.hit, info.labels.per_sample_max) == (0, 0, 0)
    assert [b.samples for b in info.per_range_bin] == [0] * 7
    result = run_sonarcal("info", empty)
    assert result.returncode == 0, result.stderr
    assert "│ samples " in result.stdout
    assert json.loads(run_sonarcal("info", empty, "--json").stdout)["samples"] == 0


def test_statistics_and_maps_files_are_described(files: dict[str, Any], tmp_path: Path) -> None:
    """The two .npz kinds extract --stats and convert --npz write, as a table and as --json."""
    log, stats, samples = files["log"], tmp_path / "st.npz", tmp_path / "s.npz"
    for args in (("-o", stats, "--stats"), ("-o", samples)):
        assert run_sonarcal("extract", log, *args).returncode == 0
    maps, one_world = tmp_path / "maps.npz", tmp_path / "one-world.mcap"
    write_simulation_log(one_world, default_config(), episodes=30, seed=1)
    done = run_sonarcal("convert", one_world, "--model", files["model"], "-o", tmp_path / "g.mcap",
                        "--npz", maps)  # fmt: skip
    assert done.returncode == 0, done.stderr
    info = describe(stats)
    assert isinstance(info, StatsDescription)
    table = load_stats(stats)
    labels = load_samples(samples).labels
    assert (info.samples, info.readings) == (len(labels), 60)
    assert (info.distinct_ranges, info.blocks) == (table.ranges.size, table.block_samples.size)
    assert (info.free_labels, info.hit_labels) == ((labels == 0).sum(), (labels == 1).sum())
    assert info.counts["readings"] == 60
    assert info.sources[0]["path"] == str(log)
    shown = run_sonarcal("info", stats)
    assert shown.returncode == 0, shown.stderr
    assert f"{stats}: statistics (extract --stats)" in shown.stdout
    assert "what extract counted" in shown.stdout
    data = json.loads(run_sonarcal("info", stats, "--json").stdout)
    assert data == json.loads(json.dumps(info.to_json()))
    assert (data["kind"], data["samples"], data["blocks"]) == ("stats", info.samples, info.blocks)

    described = describe(maps)
    assert isinstance(described, MapsDescription)
    with np.load(maps) as arrays:
        shapes = {n: arrays[n].shape for n in arrays.files if n != "meta"}
        origin = tuple(arrays["odom_origin"])
    assert {a.name: a.shape for a in described.arrays} == shapes
    assert described.origin == origin
    assert (described.resolution, described.converted, described.odom_frame) == (
        0.25,
        30,
        "odom",
    )
    assert described.ground_truth is not None
    network = described.ground_truth["models"]["network"]
    shown = run_sonarcal("info", maps)
    assert shown.returncode == 0, shown.stderr
    assert f"{maps}: maps (convert --npz)" in shown.stdout
    assert "odom_probability" in shown.stdout
    assert "the odom map against the ground truth" in shown.stdout
    assert f"{network['brier']:.4g}" in shown.stdout
    data = json.loads(run_sonarcal("info", maps, "--json").stdout)
    assert data["kind"] == "maps"
    assert data["arrays"][0] == {"name": "local_known", "shape": [64, 64], "dtype": "bool"}
