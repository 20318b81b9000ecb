"""What ``sonarcal convert`` reports and keeps besides the grids: summary, truth, npz, model.

Helpers of :mod:`sonarcal.maps.convert` (split off to keep each module to one concern): the summary
and its warnings, the ground-truth report (:func:`sonarcal.maps.mapscore.score_map` per model), the
grids file's metadata record, the ``--npz`` arrays and meta, and the adapted model with its history.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._version import __version__
from ..core.npzfile import MAPS_FORMAT_VERSION
from ..core.samples import file_sha256
from ..logs.topics import MAP_TOPIC, natural_key
from ..logs.totals import DamageSummary, Dropped
from ..models.modelfile import TrainedModel
from .mapfusion import AdaptationSummary
from .mapscore import MapScores, score_map
from .truthstream import OdometryDrift

if TYPE_CHECKING:
    from .run import ConvertOptions, ConvertRun


def _sources(paths: list[Path]) -> list[dict[str, str]]:
    out = []
    for path in paths:
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        out += [{"path": str(p), "sha256": file_sha256(p)} for p in files]
    return out


@dataclass(frozen=True)
class GroundTruthReport:
    """The fused maps scored on a simulated world's truth: the odom frame's pose in ``map``
    (x, y metres, yaw rad, from the first reading with a true pose), the odometry's drift, and
    each map's scores by model name (the sensor model first, then ``--compare``'s)."""

    map_from_odom: tuple[float, float, float]
    odometry_drift: OdometryDrift | None
    models: dict[str, MapScores]

    def to_json(self) -> dict[str, Any]:
        return asdict(self) | {"map_from_odom": list(self.map_from_odom)}


def ground_truth_report(run: ConvertRun, warnings: list[str]) -> GroundTruthReport | None:
    truth = run.truth
    if not truth.maps:
        return None
    if len(truth.maps) > 1:
        warnings.append(
            f"the input holds {len(truth.maps)} different ground-truth maps (several worlds); "
            "the maps are not compared with the truth"
        )
        return None
    if truth.map_from_odom is None:
        warnings.append("no ground-truth pose at any converted reading; no truth comparison")
        return None
    maps = {run.options.sensor_model: run.fusion.odom}
    maps |= {name: odom for name, (_, odom) in run.compare.items()}
    scores = {
        name: MapScores.from_json(
            score_map(
                odom.probabilities(),
                odom.known,
                odom.origin,
                odom.resolution,
                truth=truth.maps[0],
                map_from_odom=truth.map_from_odom,
            )
        )
        for name, odom in maps.items()
    }
    x, y, yaw = (float(v) for v in truth.map_from_odom)
    return GroundTruthReport((x, y, yaw), truth.drift(), scores)


@dataclass(frozen=True)
class OdomMapSummary:
    """The fused ``odom`` map at the end: size (cells), resolution (m), origin (x, y, yaw)."""

    frame: str
    width: int
    height: int
    resolution: float
    origin: tuple[float, ...]
    known_cells: int
    cells_not_mapped: int


@dataclass(frozen=True)
class ConvertSummary:
    """What ``convert`` read, converted, wrote and scored (``convert --json``: :meth:`to_json`,
    beside the CLI's own ``npz`` and ``saved_model``). ``fusion`` is the JSON of the policy
    applied."""

    output: str
    readings: int
    converted: int
    sensors: dict[str, int]
    no_echo: int
    too_close: int
    max_as_no_echo: int
    dropped: Dropped
    messages: dict[str, int]
    maps_written: int
    reading_prior: str
    sensor_model: str
    fusion: dict[str, Any]
    odom_map: OdomMapSummary
    adaptation: AdaptationSummary | None
    ground_truth: GroundTruthReport | None
    damage: DamageSummary

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["odom_map"]["origin"] = list(self.odom_map.origin)
        out["damage"] = self.damage.to_json()
        out["ground_truth"] = None if self.ground_truth is None else self.ground_truth.to_json()
        out["adaptation"] = None if self.adaptation is None else self.adaptation.to_json()
        return out


def run_summary(run: ConvertRun, output: Path) -> tuple[ConvertSummary, list[str]]:
    totals, odom = run.totals, run.fusion.odom
    warnings = totals.warnings("every complete reading was converted")
    warnings += totals.frame_warnings()
    if run.options.fusion == "model" and run.model.fusion is None:
        warnings.append(
            "the model file records no fusion policy (made before sonarcal learned one): "
            "its evidence was fused in every cell at full weight"
            + ("" if run.options.temper is None else ", --temper unused")
            + "; retrain it for better maps"
        )
    limits = {v[:2] for per_frame in totals.limits.values() for v in per_frame}
    model_limits = (run.model.sensor.min_range, run.model.sensor.max_range)
    if any(not np.allclose(lim, model_limits, rtol=1e-6) for lim in limits):  # float32 fields
        warnings.append(
            f"the log's sensor limits {sorted(limits)} differ from the model's {model_limits} m; "
            "readings are clipped onto the model's"
        )
    warnings += run.model.sensor.warnings()
    warnings += run.notes
    counts = totals.reading_counts()
    summary = ConvertSummary(
        output=str(output),
        readings=totals.readings,
        converted=run.converted,
        sensors=dict(sorted(run.per_sensor.items(), key=lambda kv: natural_key(kv[0]))),
        no_echo=counts["no_echo"],
        too_close=counts["too_close"],
        max_as_no_echo=counts["max_as_no_echo"],
        dropped=totals.dropped(run.no_odometry),
        messages=dict(sorted(run.grids.counts.items())),
        maps_written=run.grids.counts.get(MAP_TOPIC, 0),
        reading_prior=run.options.reading_prior,
        sensor_model=run.options.sensor_model,
        fusion=_fusion_summary(run),
        odom_map=OdomMapSummary(
            frame=run.frames[0],
            width=int(odom.logodds.shape[1]),
            height=int(odom.logodds.shape[0]),
            resolution=odom.resolution,
            origin=tuple(odom.origin.tolist()),
            known_cells=int(np.count_nonzero(odom.known)),
            cells_not_mapped=odom.cells_not_mapped,
        ),
        adaptation=None if run.adaptation is None else run.adaptation.summary(),
        ground_truth=ground_truth_report(run, warnings),
        damage=totals.damage(),
    )
    return summary, warnings


def _fusion_summary(run: ConvertRun) -> dict[str, Any]:
    """How the learned models were fused (:func:`sonarcal.maps.convert.fusion_policy`)."""
    policy = run.network.policy
    if policy is None:
        return {"policy": "plain"}
    return {"policy": "model", **policy.to_json()}


def grids_metadata(
    paths: list[Path], model: TrainedModel, options: ConvertOptions
) -> dict[str, str]:
    return {
        "sonarcal_version": __version__,
        "command": "convert",
        "options": json.dumps(options.to_json(), sort_keys=True),
        "sources": json.dumps(_sources(paths)),
        "model": json.dumps(
            {
                "grid": model.grid.to_json(),
                "sensor": model.sensor.to_json(),
                "samples_sha256": model.meta.get("samples_sha256"),
            },
            sort_keys=True,
        ),
    }


def map_arrays(run: ConvertRun) -> dict[str, np.ndarray]:
    odom, local = run.fusion.odom, run.fusion.local
    return {
        "odom_logodds": odom.logodds.copy(),
        "odom_probability": odom.probabilities(),
        "odom_known": odom.known.copy(),
        "odom_origin": odom.origin.copy(),
        "local_logodds": local.logodds.copy(),
        "local_known": local.known.copy(),
    }


def maps_meta(run: ConvertRun, summary: ConvertSummary) -> dict[str, Any]:
    return {
        "kind": "maps",
        "format_version": MAPS_FORMAT_VERSION,
        "sonarcal_version": __version__,
        "resolution": run.model.grid.resolution,
        "odom_frame": run.frames[0],
        "body_frame": run.frames[1],
        "local_cells": run.fusion.local.grid.cells,
        "options": run.options.to_json(),
        "converted": summary.converted,
        "ground_truth": None if summary.ground_truth is None else summary.ground_truth.to_json(),
    }


def adapted_model(run: ConvertRun, paths: list[Path]) -> TrainedModel:
    assert run.adaptation is not None
    model = run.model
    record = {**run.adaptation.summary().to_json(), "sources": [str(p) for p in paths]}
    history = [*model.meta.get("adaptation", []), record]
    meta = {**model.meta, "adaptation": history}
    return replace(model, network=run.adaptation.network, meta=meta)  # its fusion policy kept
