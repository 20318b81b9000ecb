"""Training orchestration, the model file and evaluation (library level)."""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

import sonarcal
from sonarcal import Grid, InputError
from sonarcal.core.npzfile import write_npz
from sonarcal.core.samples import Samples, SensorLimits, save_samples
from sonarcal.models import training
from sonarcal.models.baselines import (
    BaseRateModel,
    GaussianModel,
    HistogramModel,
    PriorModel,
    gaussian_probability,
)
from sonarcal.models.evaluation import evaluate_model, range_bin_index
from sonarcal.models.fieldofview import in_beam_cells
from sonarcal.models.metrics import Score
from sonarcal.models.modelfile import TrainedModel, save_model
from sonarcal.models.network import RBFNetwork, time_split
from sonarcal.models.rangestats import InputAxis
from sonarcal.models.synthetic import synthetic_samples
from sonarcal.models.training import train_model
from tests.conftest import assert_same_bytes

SPEC_KEYS = {"n_samples", "n_labels", "models"}
MODELS = {"network", "gaussian", "histogram", "base_rate", "prior"}
METRICS = {"brier", "log_loss", "ece"}


GRID = Grid(8, 0.5)  # the same 4 m as the default 16 × 16 grid, four times fewer outputs


@pytest.fixture(scope="module")
def samples() -> Samples:
    return synthetic_samples(8000, rng=np.random.default_rng(0), grid=GRID)


@pytest.fixture(scope="module")
def model(samples: Samples) -> TrainedModel:
    return train_model(samples, samples_sha256="ab" * 32)


def test_model_file_round_trip(tmp_path: Path, model: TrainedModel) -> None:
    path = tmp_path / "model.npz"
    save_model(path, model, force=False)
    back = sonarcal.load_model(path)
    ranges = np.array([0.25, 1.0, 2.2, 3.0, np.inf, -np.inf])
    np.testing.assert_array_equal(back.predict(ranges), model.predict(ranges))
    for name in ("gaussian", "histogram", "base_rate", "prior"):
        np.testing.assert_array_equal(
            back.baselines[name].predict(ranges), model.baselines[name].predict(ranges)
        )
    assert back.grid == model.grid
    assert back.sensor == model.sensor
    meta = back.meta
    assert meta["kind"] == "model"
    assert meta["format_version"] == 2
    assert meta["samples_sha256"] == "ab" * 32
    assert meta["seed"] == 0
    assert meta["network"]["hyper_parameters"]["hidden"] == 20
    assert meta["input_axis"]["pos_inf_position"] == pytest.approx(3.0 + 2.8 / 17)
    assert set(meta["scores"]["validation"]) == set(meta["scores"]["test"]) == MODELS
    curve = meta["training_curve"]
    assert len(curve["step"]) == len(curve["validation_loss"]) >= 2
    assert "seconds" not in curve  # wall time would break byte-identical files
    assert set(meta["baselines"]["gaussian"]) >= {"sigma0", "sigma1", "beam", "detection"}


def test_same_seed_gives_a_byte_identical_model_file(tmp_path: Path, samples: Samples) -> None:
    small = samples.select(slice(0, 2000))
    for optimizer in ("fast", "delta"):
        paths = []
        for run in range(2):
            model = train_model(small, optimizer=optimizer, epochs=3, seed=7)  # type: ignore[arg-type]
            paths.append(tmp_path / f"{optimizer}{run}.npz")
            save_model(paths[-1], model, force=False)
        assert_same_bytes(paths[0], paths[1])


def test_scores_are_those_of_the_validation_and_the_held_out_test_split(
    samples: Samples, model: TrainedModel
) -> None:
    fitted, test = time_split(samples, 0.2)
    train, validation = time_split(fitted, 0.2)
    assert model.meta["scores"]["validation"] == evaluate_model(model, validation).models_json()
    assert model.meta["scores"]["test"] == evaluate_model(model, test).models_json()
    assert model.meta["network"]["n_validation"] == len(validation) == 1280
    assert model.meta["n_test"] == len(test) == 1600
    assert model.meta["network"]["n_train"] == len(train) == 5120
    # every baseline saw the training part only: the base rate is its label frequency
    hits = (train.labels == 1).sum(axis=0)
    labelled = (train.labels >= 0).sum(axis=0)
    np.testing.assert_allclose(
        model.baselines["base_rate"].predict(np.array([1.0]))[0], (hits + 0.5) / (labelled + 1)
    )


def test_without_a_test_part_the_network_sees_what_it_did_before(samples: Samples) -> None:
    small = samples.select(slice(0, 2000))
    model = train_model(small, test_fraction=0.0, epochs=3)
    assert model.meta["scores"]["test"] is None
    assert model.meta["network"]["n_train"] == 1600
    with pytest.raises(InputError, match="test-fraction"):
        train_model(small, test_fraction=1.0)


def test_held_out_scores_in_and_off_the_beam(model: TrainedModel) -> None:
    """On a cone-shaped truth the fitted cone is hard to beat; every model beats 0.5 in the beam."""
    held_out = synthetic_samples(4000, rng=np.random.default_rng(99), grid=GRID)
    report = evaluate_model(model, held_out)
    brier = {name: report.models[name].brier for name in MODELS}
    beam = {name: report.models[name].in_beam.brier for name in MODELS}
    assert brier["gaussian"] < brier["base_rate"] < brier["prior"] == pytest.approx(0.25)
    assert brier["network"] < brier["histogram"]
    assert beam["gaussian"] < beam["network"] < beam["base_rate"] < beam["prior"]


def test_evaluate_report_keys(model: TrainedModel, samples: Samples) -> None:
    report = evaluate_model(model, samples.select(slice(0, 500)))
    as_json = report.to_json()
    assert set(as_json) == SPEC_KEYS | {"per_range_bin"}
    assert set(report.models) == MODELS
    assert all(set(m) == METRICS | {"in_beam"} for m in as_json["models"].values())
    assert all(set(m["in_beam"]) == METRICS | {"n_labels"} for m in as_json["models"].values())
    bins = report.per_range_bin
    assert [b.range for b in bins[-2:]] == ["too close", "no echo"]
    assert sum(b.n_samples for b in bins) == 500
    assert sum(b.n_labels for b in bins) == report.n_labels


def _fixed_model(grid: Grid, sensor: SensorLimits) -> TrainedModel:
    """Zero network weights (0.5 everywhere); histogram 0.8 for finite readings, 0.1 at +inf."""
    axis = InputAxis(sensor.min_range, sensor.max_range, 4)
    network = RBFNetwork.from_parameters(
        axis, grid, axis.centres(), np.full(4, axis.spacing / 2), np.zeros((4, 2, 2)), hidden=4
    )
    probabilities = np.stack([np.full((2, 2), 0.8), np.full((2, 2), 0.5), np.full((2, 2), 0.1)])
    histogram = HistogramModel.from_parameters(
        np.array([sensor.min_range, sensor.max_range]), probabilities, grid, sensor
    )
    baselines = {
        "gaussian": PriorModel.for_grid(grid),
        "histogram": histogram,
        "prior": PriorModel.for_grid(grid),
    }
    return TrainedModel(grid, sensor, network, baselines)  # type: ignore[arg-type]


def test_evaluate_by_hand_on_a_tiny_input() -> None:
    grid, sensor = Grid(2, 0.5), SensorLimits(0.2, 3.0, 0.5)
    model = _fixed_model(grid, sensor)
    labels = np.full((2, 2, 2), -1, dtype=np.int8)
    labels[0, 0, 0], labels[0, 1, 1] = 1, 1  # reading 1.0 m: two hits
    labels[1, 0, 1] = 0  # no echo: one free cell
    tiny = Samples(
        np.array([1.0, np.inf], dtype=np.float32), labels, np.array([0.0, 1.0]), grid, sensor
    )
    report = evaluate_model(model, tiny)
    assert report.n_samples == 2
    assert report.n_labels == 3
    network = report.models["network"]
    assert network.brier == pytest.approx(0.25)
    assert network.log_loss == pytest.approx(math.log(2))
    assert network.ece == pytest.approx(abs(2 / 3 - 0.5))
    histogram = report.models["histogram"]
    assert histogram.brier == pytest.approx((0.2**2 + 0.2**2 + 0.1**2) / 3)
    assert histogram.log_loss == pytest.approx(-(2 * math.log(0.8) + math.log(0.9)) / 3)
    # bins: [0.8, 0.9) two hits at 0.8 (gap 0.2 each), [0.1, 0.2) one free at 0.1 (gap 0.1)
    assert histogram.ece == pytest.approx((0.2 + 0.2 + 0.1) / 3)
    bins = {b.range: b.models for b in report.per_range_bin}
    assert _brier(bins["no echo"]["histogram"]) == pytest.approx(0.01)
    assert _brier(bins["0.76–1.32 m"]["histogram"]) == pytest.approx(0.04)
    assert bins["too close"]["network"] is None  # no labels there


def test_in_beam_scores_count_the_cells_in_the_field_of_view_by_hand() -> None:
    # 4 × 4 cells of 0.5 m; a 1 rad field of view holds only the centres (0.75, ±0.25), at 18.4°
    grid, sensor = Grid(4, 0.5), SensorLimits(0.2, 3.0, 1.0)
    np.testing.assert_array_equal(np.argwhere(in_beam_cells(grid, sensor)), [[1, 3], [2, 3]])
    labels = np.full((3, 4, 4), -1, dtype=np.int8)
    labels[0, 1, 3], labels[0, 2, 3], labels[0, 2, 2] = 1, 0, 0  # two in the beam, one not
    labels[1, 2, 3], labels[1, 0, 0] = 1, 0
    labels[2, 3, 3] = 1  # at 45°: outside
    samples = Samples(
        np.array([1.0, 2.0, np.inf], dtype=np.float32), labels, np.arange(3.0), grid, sensor
    )
    base = np.full((4, 4), 0.2)
    axis = InputAxis(sensor.min_range, sensor.max_range, 4)
    network = RBFNetwork.from_parameters(
        axis, grid, axis.centres(), np.full(4, axis.spacing / 2), np.zeros((4, 4, 4)), hidden=4
    )
    model = TrainedModel(
        grid, sensor, network, {"base_rate": BaseRateModel.from_parameters(base, grid)}
    )
    report = evaluate_model(model, samples)
    beam = report.models["base_rate"].in_beam
    assert beam.n_labels == 3 == report.models["network"].in_beam.n_labels
    assert beam.brier == pytest.approx((0.8**2 + 0.2**2 + 0.8**2) / 3)
    assert report.models["base_rate"].brier == pytest.approx((3 * 0.8**2 + 3 * 0.2**2) / 6)
    unknown = Samples(samples.ranges, labels, samples.stamps, grid, SensorLimits(0.2, 3.0))
    assert evaluate_model(model, unknown).models["network"].in_beam.n_labels == 0


def test_a_format_1_model_file_loads_without_a_base_rate(
    tmp_path: Path, model: TrainedModel, samples: Samples
) -> None:
    """Files from before the base rate: no base_rate model, the Gaussian keeps its prior 0.5."""
    current = tmp_path / "model.npz"
    save_model(current, model, force=False)
    old = tmp_path / "old.npz"
    _rewrite(current, old, drop="base_rate_probabilities", meta_update={"format_version": 1})
    back = sonarcal.load_model(old)
    assert "base_rate" not in back.models()
    gaussian = model.baselines["gaussian"]
    assert isinstance(gaussian, GaussianModel)
    ranges = np.array([0.5, 1.5, np.inf])
    np.testing.assert_array_equal(
        back.baselines["gaussian"].predict(ranges),
        gaussian_probability(ranges, GRID, model.sensor, gaussian.params_),
    )
    report = evaluate_model(back, samples.select(slice(0, 200)))
    assert set(report.models) == MODELS - {"base_rate"}
    save_model(tmp_path / "again.npz", back, force=False)  # e.g. convert --adapt --save-model
    assert sonarcal.load_model(tmp_path / "again.npz").meta["format_version"] == 1
    broken = tmp_path / "broken.npz"
    _rewrite(current, broken, drop="base_rate_probabilities")
    with pytest.raises(InputError, match="base_rate_probabilities"):
        sonarcal.load_model(broken)


def _brier(score: Score | None) -> float:
    assert score is not None
    return score.brier


def test_range_bins() -> None:
    sensor = SensorLimits(0.2, 3.0, 0.5)
    got = range_bin_index(np.array([0.2, 0.75, 0.77, 3.0, 5.0, np.inf, -np.inf]), sensor)
    np.testing.assert_array_equal(got, [0, 0, 1, 4, 4, 6, 5])


def test_evaluate_refuses_another_grid_and_no_labels(model: TrainedModel, samples: Samples) -> None:
    other = Samples(
        samples.ranges[:10],
        np.zeros((10, 8, 8), dtype=np.int8),
        samples.stamps[:10],
        Grid(8, 0.25),
        samples.sensor,
    )
    with pytest.raises(InputError, match="grid"):
        evaluate_model(model, other)
    unlabelled = Samples(
        samples.ranges[:10],
        np.full((10, 8, 8), -1, dtype=np.int8),
        samples.stamps[:10],
        samples.grid,
        samples.sensor,
    )
    with pytest.raises(InputError, match="no labelled cells"):
        evaluate_model(model, unlabelled)
    with pytest.raises(InputError, match="no labelled cells"):
        train_model(unlabelled)


def _rewrite(
    source: Path, target: Path, *, drop: str = "", meta_update: dict[str, object] | None = None
) -> None:
    with np.load(source, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files if name not in ("meta", drop)}
        meta = json.loads(str(archive["meta"]))
    meta.update(meta_update or {})
    write_npz(target, arrays, meta, force=True)


def test_load_refuses_wrong_kind_newer_version_missing_arrays_and_pickles(
    tmp_path: Path, model: TrainedModel, samples: Samples
) -> None:
    good = tmp_path / "model.npz"
    save_model(good, model, force=False)
    save_samples(tmp_path / "samples.npz", samples.select(slice(0, 10)), meta={}, force=False)
    with pytest.raises(InputError, match="not a sonarcal model file"):
        sonarcal.load_model(tmp_path / "samples.npz")
    _rewrite(good, tmp_path / "newer.npz", meta_update={"format_version": 3})
    with pytest.raises(InputError, match="newer"):
        sonarcal.load_model(tmp_path / "newer.npz")
    _rewrite(good, tmp_path / "missing.npz", drop="network_weights")
    with pytest.raises(InputError, match="network_weights"):
        sonarcal.load_model(tmp_path / "missing.npz")
    _rewrite(
        good,
        tmp_path / "badmeta.npz",
        meta_update={"network": {"hyper_parameters": {"hidden": "x"}}},
    )
    with pytest.raises(InputError, match=r"malformed|hidden"):
        sonarcal.load_model(tmp_path / "badmeta.npz")
    pickled = tmp_path / "pickled.npz"
    np.savez(
        pickled,
        meta=np.array(json.dumps({"kind": "model", "format_version": 1})),
        network_weights=np.array([{"a": 1}], dtype=object),
    )
    with pytest.raises(InputError, match="object array"):
        sonarcal.load_model(pickled)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a readable"):
        sonarcal.load_model(tmp_path / "junk.npz")
    assert zipfile.is_zipfile(good)


def test_the_model_file_keeps_the_fusion_policy_and_older_files_have_none(
    tmp_path: Path, model: TrainedModel
) -> None:
    assert model.fusion is not None
    path = tmp_path / "model.npz"
    save_model(path, model, force=False)
    back = sonarcal.load_model(path)
    assert back.fusion is not None
    np.testing.assert_array_equal(back.fusion.mask, model.fusion.mask)
    assert (back.fusion.temper, back.fusion.no_echo, back.fusion.bin_width) == (1.0, False, 0.1)
    assert back.fusion.novelty_window == 100
    assert back.meta["fusion"]["mask_cells"] == int(model.fusion.mask.sum()) > 0
    _rewrite(path, tmp_path / "old.npz", drop="fusion_mask")  # as sonarcal wrote before the mask
    assert sonarcal.load_model(tmp_path / "old.npz").fusion is None
    with np.load(path) as archive:
        arrays = {name: archive[name] for name in archive.files if name != "meta"}
        meta = json.loads(str(archive["meta"]))
    arrays["fusion_mask"] = arrays["fusion_mask"][:3]
    write_npz(tmp_path / "bad.npz", arrays, meta, force=False)
    with pytest.raises(InputError, match="fusion_mask"):
        sonarcal.load_model(tmp_path / "bad.npz")


def test_baselines_fitted_beside_the_network_equal_those_fitted_after_it(
    model: TrainedModel, samples: Samples, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(training, "_concurrently", lambda first, second: (first(), second()))
    serial = train_model(samples, samples_sha256="ab" * 32)
    save_model(tmp_path / "threaded.npz", model, force=False)
    save_model(tmp_path / "serial.npz", serial, force=False)
    assert_same_bytes(tmp_path / "threaded.npz", tmp_path / "serial.npz")


def test_the_baselines_thread_runs_in_the_callers_numpy_error_state() -> None:
    with np.errstate(divide="raise"):
        here, there = training._concurrently(
            lambda: np.geterr()["divide"], lambda: np.geterr()["divide"]
        )
    assert (here, there) == ("raise", "raise")
