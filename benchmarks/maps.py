"""Map benchmark (issue 11): mapping drives fused with every sensor model, scored on the truth.

``python -m benchmarks --only maps``. Worlds: the demo's office (``sonarcal/data/demo_world.toml``),
a cluttered room and a specular corridor (``benchmarks/worlds/``); three seeds each; exact and
the simulator's default odometry; the single front sonar. Every run is one mapping drive
(``mapping.duration`` s, 10 Hz, wander) fused in memory exactly as ``convert`` fuses it
(:mod:`benchmarks.drivemaps`) and scored with the one map score (:mod:`sonarcal.maps.mapscore`).

Models:

- ``network``: the learned model, trained only on sense-and-drive calibration logs of random
  worlds (the demo's calibration: simulator defaults, seed 0), never on a test world; fused as
  ``convert`` fuses it by default: its evidence against its base rate over the drive's readings,
  with the fusion policy ``train`` stored (:mod:`sonarcal.models.support`: the information mask,
  the temper, no update on a no-echo reading);
- ``network-plain``: the same network fused in every cell at full weight (``convert --fusion
  plain``, the paper's independent-opinion fusion);
- ``network-beam`` (the learned model the win fractions are for): a network trained the same way
  on a calibration whose first segment goes straight ahead half the time
  (``drive.straight_first = 0.5``), fused as ``network`` with its own stored policy;
- ``tuned-cone``: the cone ``train`` fitted to ``network-beam``'s training labels
  (:mod:`sonarcal.models.conefit`), what ``convert --compare tuned-cone`` fuses;
- ``gaussian``: the fitted Gaussian baseline stored with ``network``, fused as ``network``;
- ``cone``, ``range-sensor-layer``: :mod:`sonarcal.maps.classical` at their definitions;
- ``map-tuned-cone``: the cone's parameters grid-searched (coordinate-wise, two sweeps) for the best
  mean ``AUC − Brier`` on calibration mapping drives in random worlds (seeds of their own), never
  on the test drives: what a careful engineer with ground truth gets by hand.

**The ring** (issue 12): the same worlds, seeds and odometry with the Pioneer's front 8 sonars
(``pioneer3dx-front``) fired in turn at 25 Hz on the one sonar's path
(:func:`sonarcal.sim.mapping.run_mapping_drive`), 2.5 times its readings. Learned: ``ring-network``,
one model of the pooled samples of a ring calibration (``network-beam``'s protocol, the same
episodes, every transducer read at each); ``ring-per-sensor``, one model per transducer from its
own samples (``train --per-sensor``); ``ring-network-tempered``, the same model fused
at the temper the ring's calibration mapping drives choose (``convert --temper``; ``train``
stores 1, the single sonar's choice); ``ring-tuned-cone`` from ``ring-network``'s labels. Baselines
as above, ``map-tuned-cone`` tuned again on ring calibration drives. Each ring run also holds
``single``, the single sonar's ``network-beam`` map of the same path.

The calibration drives also check the stored policy: the fusion they would choose for
``network-beam`` (bin width, temper, no-echo rule) is reported beside the one ``train`` stores.

The suite's JSON key ``maps`` holds: ``runs`` (world, seed, odometry, and per model ``auc`` and
``brier``), ``learned_wins_auc`` / ``learned_wins_brier`` (the fraction of runs where the
learned map beats every baseline: higher AUC, lower Brier), ``wins_by_learned_model``,
``median_auc`` and ``median_brier`` per model, ``per_world`` medians, the cones' parameters and
the sizes; ``ring`` the same for the ring runs, with ``ring_beats_single`` (the fraction of runs
whose ``ring-network`` map beats the single sonar's ``network-beam`` map of the same path, AUC
and Brier) and ``per_sensor_beats_pooled``.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from sonarcal.core.ring import Ring, load_ring, transducer_frame
from sonarcal.core.samples import Samples
from sonarcal.demo import CALIBRATION_SEED, calibration_config, data_file
from sonarcal.labels.extract import ExtractOptions, extract_samples
from sonarcal.logs.simlog import write_simulation_log
from sonarcal.logs.topics import RING_RANGE_GLOB
from sonarcal.maps.classical import ConeModel, RangeSensorLayerModel
from sonarcal.models.modelfile import Predictor, TrainedModel
from sonarcal.models.support import FusionPolicy, information_mask
from sonarcal.models.training import train_model
from sonarcal.sim.config import EXACT_ODOMETRY, SimConfig, default_config, with_overrides
from sonarcal.sim.files import load_world
from sonarcal.sim.mapping import run_mapping_drive
from sonarcal.sim.world import World, random_world

from .drivemaps import Drive, Fusing, drive_from_episodes, map_score, map_score_per_transducer

HERE = Path(__file__).resolve().parent
WORLDS = {
    "office": data_file("demo_world.toml"),
    "cluttered-room": HERE / "worlds" / "cluttered_room.toml",
    "specular-corridor": HERE / "worlds" / "specular_corridor.toml",
}
ODOMETRY = ("exact", "default")
LEARNED = "network-beam"
LEARNED_MODELS = ("network", "network-plain", "network-beam", "tuned-cone")
RING_LEARNED = "ring-network"
RING_LEARNED_MODELS = (
    "ring-network",
    "ring-network-tempered",
    "ring-per-sensor",
    "ring-tuned-cone",
)
CLASSICAL_FUSING = Fusing(base_rate=False)
TUNING_SEED = 1000  # calibration mapping drives: their own seeds and random worlds
TUNE_GRID: dict[str, tuple[Any, ...]] = {
    "half_angle": tuple(math.radians(a) for a in (5.0, 7.5, 10.0, 15.0, 20.0)),
    "p_free": (0.3, 0.4, 0.45),
    "p_occ": (0.6, 0.7, 0.85, 0.95),
    "arc": (0.5, 1.0, 2.0),
    "no_echo_free": (0.0, 0.25, 0.5),
}


@dataclass(frozen=True)
class Sizes:
    """How big a benchmark (the full one, ``quick``, or a test's tiny one)."""

    calibration_episodes: int = 8000
    drive_seconds: float = 300.0
    seeds: tuple[int, ...] = (1, 2, 3)
    tuning_drives: int = 3
    tuning_sweeps: int = 2
    worlds: tuple[str, ...] = tuple(WORLDS)
    beam_calibration: float = 0.5  # drive.straight_first of network-beam's calibration
    ring: str | None = "pioneer3dx-front"  # None: no ring runs


QUICK = Sizes(calibration_episodes=3000, drive_seconds=120.0, tuning_drives=2)


def train_learned(
    sizes: Sizes, workdir: Path, *, straight_first: float = 0.0, ring: Ring | None = None
) -> tuple[TrainedModel, Samples]:
    """The learned model from a sense-and-drive calibration log of random worlds (the demo's;
    ``straight_first``: ``drive.straight_first``; ``ring``: every transducer read at each
    episode, samples pooled), and its samples."""
    log = workdir / f"calibration-{straight_first}-{ring is not None}.mcap"
    config = with_overrides(calibration_config(), **{"drive.straight_first": straight_first})
    write_simulation_log(
        log, config, episodes=sizes.calibration_episodes, seed=CALIBRATION_SEED, ring=ring
    )
    topics = RING_RANGE_GLOB if ring is not None else ExtractOptions().range_topic
    samples = extract_samples([log], ExtractOptions(range_topic=topics)).samples
    return train_model(samples, hidden=20, seed=CALIBRATION_SEED), samples


def train_per_transducer(samples: Samples, ring: Ring) -> list[TrainedModel]:
    """One model per transducer of ``ring`` (in its row order) from its own samples, as
    ``train --per-sensor`` fits them."""
    own = {part.transducers[0].frame: part for part in samples.per_transducer()}
    if not own:
        raise ValueError("per-transducer training needs samples that name their transducers")
    return [
        train_model(own[transducer_frame(int(i))], hidden=20, seed=CALIBRATION_SEED)
        for i in ring.ids
    ]


def mapping_drive(config: SimConfig, world: World, seed: int, ring: Ring | None = None) -> Drive:
    mounts = None if ring is None else ring.poses
    episodes = run_mapping_drive(config, seed=seed, world=world, ring=mounts)
    return drive_from_episodes(episodes, config, world, mounts)


def _drive_config(seconds: float, odometry: str) -> SimConfig:
    cfg = with_overrides(default_config(), **{"mapping.duration": seconds})
    return with_overrides(cfg, **EXACT_ODOMETRY) if odometry == "exact" else cfg


def calibration_drives(sizes: Sizes, ring: Ring | None = None) -> list[Drive]:
    """Mapping drives in random worlds of their own seeds: what tuning may look at."""
    cfg = _drive_config(sizes.drive_seconds, "exact")
    return [
        mapping_drive(
            cfg,
            random_world(cfg.world, rng=np.random.default_rng(TUNING_SEED + k)),
            TUNING_SEED + k,
            ring,
        )
        for k in range(sizes.tuning_drives)
    ]


def _objective(scores: list[dict[str, Any]]) -> float:
    return float(np.mean([s["auc"] - s["brier"] for s in scores]))


def tune_cone(
    model: TrainedModel, sizes: Sizes, drives: list[Drive]
) -> tuple[ConeModel, list[dict[str, Any]]]:
    """The cone's parameters, coordinate-wise grid search on calibration mapping drives."""
    fov = default_config().sonar.field_of_view
    best = ConeModel(model.grid, fov, half_angle=fov / 2.0)
    trail: list[dict[str, Any]] = []
    cache: dict[tuple[Any, ...], float] = {}

    def objective(cone: ConeModel) -> float:
        key = tuple(sorted(cone.to_json().items()))
        if key not in cache:
            scores = [map_score(d, cone, model.grid, CLASSICAL_FUSING) for d in drives]
            cache[key] = _objective(scores)
            trail.append({**cone.to_json(), "objective": cache[key]})
        return cache[key]

    for _ in range(sizes.tuning_sweeps):
        for name, values in TUNE_GRID.items():
            candidates = [best.with_parameters(**{name: v}) for v in values]
            best = max([best, *candidates], key=objective)
    return best, trail


TEMPERS = (1.0, 0.5, 0.3, 0.1)  # on top of the novelty weights
BIN_WIDTHS = (0.05, 0.1, 0.25, 0.5)  # m: the information mask's range bins


def tune_learned_fusion(
    model: TrainedModel, samples: Samples, drives: list[Drive]
) -> tuple[Fusing, list[dict[str, Any]]]:
    """The fusion the calibration drives would choose for a learned model: the information mask
    from its own training samples; the mask's bin width, the temper (on top of the novelty
    weights) and the no-echo choice by the best mean ``AUC − Brier`` on the calibration mapping
    drives (as the map-tuned cone), never the test drives."""
    trail: list[dict[str, Any]] = []
    best, best_value = Fusing(), -math.inf
    for width in BIN_WIDTHS:
        mask = information_mask(samples, bin_width=width)
        for no_echo in (True, False):
            for temper in TEMPERS:
                policy = FusionPolicy(mask, temper=temper, no_echo=no_echo, bin_width=width)
                fusing = Fusing(policy=policy)
                scores = [map_score(d, model.network, model.grid, fusing) for d in drives]
                value = _objective(scores)
                trail.append({**policy.to_json(), "objective": value})
                if value > best_value:
                    best, best_value = fusing, value
    return best, trail


Scorer = Callable[[Drive], dict[str, Any]]


def _scorer(predictor: Predictor, grid: Any, fusing: Fusing) -> Scorer:
    return lambda drive: map_score(drive, predictor, grid, fusing)


def _classical(model: TrainedModel, map_tuned: ConeModel) -> dict[str, Scorer]:
    """The baselines every drive is mapped with, fused as a user of each would."""
    fov = default_config().sonar.field_of_view
    return {
        "gaussian": _scorer(model.baselines["gaussian"], model.grid, Fusing(policy=model.fusion)),
        "cone": _scorer(ConeModel(model.grid, fov), model.grid, CLASSICAL_FUSING),
        "range-sensor-layer": _scorer(
            RangeSensorLayerModel(model.grid, fov), model.grid, CLASSICAL_FUSING
        ),
        "map-tuned-cone": _scorer(map_tuned, model.grid, CLASSICAL_FUSING),
    }


def _tuned_cone(model: TrainedModel) -> Scorer:
    fov = default_config().sonar.field_of_view
    cone = ConeModel(model.grid, fov, **model.meta["tuned_cone"])
    return _scorer(cone, model.grid, CLASSICAL_FUSING)


def tune_temper(model: TrainedModel, drives: list[Drive]) -> tuple[float, dict[float, float]]:
    """The temper (``convert --temper``) with the best mean ``AUC − Brier`` on calibration
    mapping drives for ``model`` with the rest of its stored policy, and every temper's value."""
    values = {}
    for temper in TEMPERS:
        fusing = Fusing(policy=replace(_policy(model), temper=temper))
        scores = [map_score(d, model.network, model.grid, fusing) for d in drives]
        values[temper] = _objective(scores)
    return max(values, key=values.__getitem__), values


def _policy(model: TrainedModel) -> FusionPolicy:
    if model.fusion is None:
        raise ValueError("a model trained by this sonarcal stores its fusion policy")
    return model.fusion


def _models(model: TrainedModel, beam: TrainedModel, map_tuned: ConeModel) -> dict[str, Scorer]:
    """Every model of the single sonar's runs, with how it is fused."""
    return {
        "network": _scorer(model.network, model.grid, Fusing(policy=model.fusion)),
        "network-plain": _scorer(model.network, model.grid, Fusing()),
        "network-beam": _scorer(beam.network, beam.grid, Fusing(policy=beam.fusion)),
        "tuned-cone": _tuned_cone(beam),
        **_classical(model, map_tuned),
    }


def _ring_models(
    pooled: TrainedModel, per_sensor: list[TrainedModel], map_tuned: ConeModel, temper: float
) -> dict[str, Scorer]:
    """Every model of the ring's runs: pooled (as stored, and at the calibration drives'
    ``temper``), per transducer, the baselines. The per-transducer models are fused at the
    pooled model's temper (1/t: the ring reads each place t times as often whichever model
    converts it; ``convert --temper``), each with its own mask, so that the two compare models,
    not tempers."""
    ring_temper = _policy(pooled).temper
    per = [(m.network, Fusing(policy=replace(_policy(m), temper=ring_temper))) for m in per_sensor]
    tempered = Fusing(policy=replace(_policy(pooled), temper=temper))
    return {
        "ring-network": _scorer(pooled.network, pooled.grid, Fusing(policy=pooled.fusion)),
        "ring-network-tempered": _scorer(pooled.network, pooled.grid, tempered),
        "ring-per-sensor": lambda drive: map_score_per_transducer(drive, per, pooled.grid),
        "ring-tuned-cone": _tuned_cone(pooled),
        **_classical(pooled, map_tuned),
    }


def summarise(
    runs: list[dict[str, Any]],
    learned: str = LEARNED,
    learned_models: tuple[str, ...] = LEARNED_MODELS,
) -> dict[str, Any]:
    """Win fractions and medians of runs ``{"world", …, "models": {name: {"auc", "brier"}}}``
    (``learned`` against every model not in ``learned_models``)."""
    names = list(runs[0]["models"]) if runs else []
    others = [n for n in names if n not in learned_models]
    default_learned = learned

    def wins(key: str, better: Any, learned: str = default_learned) -> float:
        won = [
            all(better(r["models"][learned][key], r["models"][o][key]) for o in others)
            for r in runs
        ]
        return float(np.mean(won)) if won else float("nan")

    def median(key: str, subset: list[dict[str, Any]]) -> dict[str, float]:
        return {n: float(np.median([r["models"][n][key] for r in subset])) for n in names}

    worlds = sorted({r["world"] for r in runs})
    per_world = {
        f"{w}/{o}": {
            "auc": median("auc", sub),
            "brier": median("brier", sub),
        }
        for w in worlds
        for o in ODOMETRY
        if (sub := [r for r in runs if r["world"] == w and r["odometry"] == o])
    }
    exact = [r for r in runs if r["odometry"] == "exact"]
    return {
        "learned_wins_auc": wins("auc", lambda a, b: a > b),
        "learned_wins_brier": wins("brier", lambda a, b: a < b),
        "wins_by_learned_model": {
            n: {
                "auc": wins("auc", lambda a, b: a > b, n),
                "brier": wins("brier", lambda a, b: a < b, n),
            }
            for n in learned_models
            if n in names
        },
        "median_auc": median("auc", runs),
        "median_brier": median("brier", runs),
        "median_auc_exact_odometry": median("auc", exact) if exact else {},
        "per_world": per_world,
    }


def _scores(scorers: dict[str, Scorer], drive: Drive) -> dict[str, dict[str, Any]]:
    return {
        name: {k: s[k] for k in ("auc", "brier", "observed")}
        for name, s in ((n, scorer(drive)) for n, scorer in scorers.items())
    }


def _test_drives(sizes: Sizes) -> list[tuple[str, str, int, SimConfig, World]]:
    """(world name, odometry, seed, config, world) of every test run."""
    out: list[tuple[str, str, int, SimConfig, World]] = []
    for world_name in sizes.worlds:
        world = load_world(WORLDS[world_name])
        for odometry in ODOMETRY:
            cfg = _drive_config(sizes.drive_seconds, odometry)
            out.extend((world_name, odometry, seed, cfg, world) for seed in sizes.seeds)
    return out


def _run_record(world: str, odometry: str, seed: int, drive: Drive, scores: Any) -> dict[str, Any]:
    return {
        "world": world,
        "seed": seed,
        "odometry": odometry,
        "readings": int(drive.ranges.shape[0]),
        "models": scores,
    }


def run_ring(
    sizes: Sizes, ring: Ring, single_runs: list[dict[str, Any]], workdir: Path
) -> dict[str, Any]:
    """The ring's runs (module docstring) beside the single sonar's ``single_runs``."""
    start = time.perf_counter()
    pooled, samples = train_learned(
        sizes, workdir, straight_first=sizes.beam_calibration, ring=ring
    )
    per_sensor = train_per_transducer(samples, ring)
    drives = calibration_drives(sizes, ring)
    map_tuned, _ = tune_cone(pooled, sizes, drives)
    temper, tempers = tune_temper(pooled, drives)
    models = _ring_models(pooled, per_sensor, map_tuned, temper)
    runs = []
    for (world_name, odometry, seed, cfg, world), single in zip(
        _test_drives(sizes), single_runs, strict=True
    ):
        drive = mapping_drive(cfg, world, seed, ring)
        record = _run_record(world_name, odometry, seed, drive, _scores(models, drive))
        record["single"] = single["models"][LEARNED]
        runs.append(record)
    summary = summarise(runs, RING_LEARNED, RING_LEARNED_MODELS)

    def beats(a: str, b: Callable[[dict[str, Any]], dict[str, Any]]) -> dict[str, float]:
        def share(key: str, better: Callable[[float, float], bool]) -> float:
            return float(np.mean([better(r["models"][a][key], b(r)[key]) for r in runs]))

        return {
            "auc": share("auc", lambda x, y: x > y),
            "brier": share("brier", lambda x, y: x < y),
        }

    _print_table(summary)
    return {
        "name": ring.name,
        "transducers": len(ring),
        "runs": runs,
        **summary,
        "ring_beats_single": beats(RING_LEARNED, lambda r: r["single"]),
        "per_sensor_beats_pooled": beats("ring-per-sensor", lambda r: r["models"][RING_LEARNED]),
        "median_single": {
            k: float(np.median([r["single"][k] for r in runs])) for k in ("auc", "brier")
        },
        "map_tuned_cone": map_tuned.to_json(),
        "tuned_cone": pooled.meta["tuned_cone"],
        "temper": {
            "stored": _policy(pooled).temper,
            "calibration_choice": temper,
            "objectives": {str(k): v for k, v in tempers.items()},
        },
        "calibration_samples": len(samples),
        "policies": {
            "ring-network": _policy(pooled).to_json(),
            "ring-per-sensor": [_policy(m).to_json() for m in per_sensor],
        },
        "seconds": time.perf_counter() - start,
    }


def run(quick: bool = False, sizes: Sizes | None = None) -> dict[str, Any]:
    sizes = sizes or (QUICK if quick else Sizes())
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        model, _ = train_learned(sizes, Path(tmp))
        beam_model, beam_samples = train_learned(
            sizes, Path(tmp), straight_first=sizes.beam_calibration
        )
    trained = time.perf_counter()
    drives = calibration_drives(sizes)
    map_tuned, trail = tune_cone(model, sizes, drives)
    beam_choice, beam_trail = tune_learned_fusion(beam_model, beam_samples, drives)
    tuning = time.perf_counter()
    models = _models(model, beam_model, map_tuned)
    runs = []
    for world_name, odometry, seed, cfg, world in _test_drives(sizes):
        drive = mapping_drive(cfg, world, seed)
        runs.append(_run_record(world_name, odometry, seed, drive, _scores(models, drive)))
    summary = summarise(runs)
    _print_table(summary)
    single_seconds = time.perf_counter() - start
    ring = None
    if sizes.ring is not None:
        with tempfile.TemporaryDirectory() as tmp:
            ring = run_ring(sizes, load_ring(sizes.ring), runs, Path(tmp))
    return {
        "runs": runs,
        **summary,
        "map_tuned_cone": map_tuned.to_json(),
        "tuned_cone": beam_model.meta["tuned_cone"],
        "tuning_evaluations": len(trail),
        "beam_fusion": {
            "stored": _policy_json(Fusing(policy=beam_model.fusion)),
            "calibration_choice": _policy_json(beam_choice),
            "trail": beam_trail,
        },
        "ring": ring,
        "sizes": asdict(sizes),
        "seconds": single_seconds,
        "seconds_train": trained - start,
        "seconds_tune": tuning - trained,
    }


def _policy_json(fusing: Fusing) -> dict[str, Any]:
    return {} if fusing.policy is None else fusing.policy.to_json()


def _print_table(summary: dict[str, Any]) -> None:
    per_world = summary["per_world"]
    names = list(summary["median_auc"])
    print("median AUC / Brier per world and odometry")
    print("  " + " | ".join(["run", *names]))
    for key, values in per_world.items():
        cells = [f"{values['auc'][n]:.3f} / {values['brier'][n]:.3f}" for n in names]
        print("  " + " | ".join([key, *cells]))
    print(
        f"learned wins: AUC {summary['learned_wins_auc']:.0%}, "
        f"Brier {summary['learned_wins_brier']:.0%}"
    )


if __name__ == "__main__":
    print(json.dumps(run(quick=False), indent=2))
