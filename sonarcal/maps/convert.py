"""``sonarcal convert``: range logs into per-reading, local and odom grids (docs/convert.md).

The adapter between the logs and the pure core. Every input is streamed window by window
(:mod:`sonarcal.logs.stream`, as extract does); each valid reading is placed at its odometry pose,
interpolated at the reading's log time, with its sensor's mount from ``/tf_static``, a constant
``/tf`` or the ring geometry (``ring``: every transducer of a ring is a sensor of its own, fused
into the same maps at its mount, its sensor grids in its frame); the readings of a window are
converted by the network in one batch (one at a time while adapting) and fused in order by
:class:`~sonarcal.maps.mapfusion.MapFusion`; the grids, ``/tf``, the copied ``/tf_static`` (plus
the mounts no transform gave) and ground truth go to the output MCAP
(:mod:`sonarcal.maps.gridswriter`). With the default ``reading_prior = "readings"`` a first pass
over the inputs measures each model's base rate (:mod:`sonarcal.maps.evidence`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from ..core.inputs import files_named
from ..core.npzfile import write_npz
from ..core.outputs import atomic_output, check_output
from ..core.progress import ProgressFn, no_progress
from ..core.records import Odometry, Readings
from ..core.ring import Ring, load_ring
from ..errors import InputError, LogError
from ..logs.poses import PoseTrack
from ..logs.rosio import LogFile
from ..logs.rosio.mcap.writer import LogWriter
from ..logs.stream import LogStream, read_logs
from ..logs.tf import StaticTree
from ..logs.topics import (
    LOCAL_MAP_TOPIC,
    MAP_FRAME,
    MAP_TOPIC,
    SENSOR_GRID_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TRUE_MAP_TOPIC,
    TRUE_POSE_TOPIC,
)
from ..logs.totals import StreamTotals
from ..models.modelfile import Predictor, TrainedModel
from ..models.network import RBFNetwork
from ..models.support import FusionPolicy
from .classical import CLASSICAL, classical_model
from .evidence import BaseRate, Evidence, RoutedEvidence
from .fusion import OdomMap
from .gridswriter import (
    Decimator,
    GridsWriter,
)
from .mapfusion import Adaptation, FusedBatch, MapFusion
from .novelty import ReadingNovelty
from .run import ConvertOptions, ConvertRun
from .serving import ModelSet
from .summary import (
    ConvertSummary,
    adapted_model,
    grids_metadata,
    map_arrays,
    maps_meta,
    run_summary,
)

__all__ = ["ConvertOptions", "ConvertResult", "convert_logs"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ConvertResult:
    """The summary, the warnings, and (with ``adapt``) the adapted model."""

    summary: ConvertSummary
    warnings: list[str]
    adapted_model: TrainedModel | None


def _copy_network(net: RBFNetwork) -> RBFNetwork:
    copy = RBFNetwork.from_parameters(
        net.axis_, net.grid_, net.centres_, net.widths_, net.weights_, **net.hyper_parameters()
    )
    copy.ridge_ = getattr(net, "ridge_", 0.0)
    return copy


@dataclass
class _Pending:
    """Readings waiting for the odometry that covers them."""

    time_ns: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    ranges: FloatArray = field(default_factory=lambda: np.zeros(0))
    sensor: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def count(self) -> int:
        return int(self.time_ns.shape[0])

    def add(self, readings: Readings) -> None:
        self.time_ns = np.concatenate([self.time_ns, readings.time_ns])
        self.ranges = np.concatenate([self.ranges, readings.range_m])
        self.sensor = np.concatenate([self.sensor, readings.sensor])

    def ready(self, horizon: int | None) -> int:
        """How many (from the front) have odometry at or after them."""
        if horizon is None:
            return 0
        return int(np.searchsorted(self.time_ns, horizon, side="right"))

    def oldest(self) -> int:
        return int(self.time_ns[0])

    def take(self, k: int) -> tuple[NDArray[np.int64], FloatArray, NDArray[np.int64]]:
        out = self.time_ns[:k], self.ranges[:k], self.sensor[:k]
        self.time_ns, self.ranges, self.sensor = (
            self.time_ns[k:],
            self.ranges[k:],
            self.sensor[k:],
        )
        return out


class _OdometryBuffer:
    """The odometry track, and which odometry messages also become ``/tf``."""

    def __init__(self, max_gap_s: float, tf_period_ns: int) -> None:
        self.track = PoseTrack(max_gap_s)
        self.decimator = Decimator(tf_period_ns)

    def add(self, odometry: Odometry) -> tuple[NDArray[np.int64], FloatArray]:
        """Odometry (k,) in; the messages (time_ns, pose) to publish as ``/tf``, finite only."""
        finite = np.isfinite(odometry.pose).all(axis=1)
        time_ns, pose = odometry.time_ns[finite], odometry.pose[finite]
        self.track.append(time_ns, pose)
        keep = self.decimator.keep(time_ns)
        return time_ns[keep], pose[keep]


class _LogConversion:
    """One input log, streamed into the run's maps and output."""

    def __init__(self, log: LogFile, run: ConvertRun) -> None:
        o = run.options
        self.run = run
        self.stream = LogStream(
            log,
            range_topic=o.range_topic,
            odom_topic=o.odom_topic,
            tree=run.tree,
            ring=run.ring,
            max_is_no_echo=o.max_is_no_echo,
            optional=(TRUE_MAP_TOPIC, TRUE_POSE_TOPIC),
        )
        for topic in self.stream.wanted:
            if topic in (TRUE_MAP_TOPIC, TRUE_POSE_TOPIC):
                info = self.stream.topics.get(topic) or log.topics()[topic]
                run.grids.channel(topic, info.msgtype, latched=topic == TRUE_MAP_TOPIC)
        self.truth_decoders = run.truth.decoders(
            log, self.stream.wanted, Decimator(round(o.tf_period_s * 1e9))
        )
        self.odometry = _OdometryBuffer(o.max_gap_s, round(o.tf_period_s * 1e9))
        self.pending = _Pending()

    def convert(self, progress: ProgressFn) -> None:
        grids = self.run.grids
        for window in self.stream.windows(progress):
            batches = window.batches
            if TF_STATIC_TOPIC in batches:
                batch = batches[TF_STATIC_TOPIC]
                grids.raw(TF_STATIC_TOPIC, batch.log_time, batch.payloads())
            self.run.truth.add(batches, grids, self.truth_decoders)
            tf_time, tf_pose = self.odometry.add(window.odometry)
            grids.transforms(TF_TOPIC, tf_time, tf_pose, *self._frames())
            self.pending.add(window.readings)
            self._convert_ready(final=False)
            grids.flush()
        self._convert_ready(final=True)
        grids.flush()
        self.run.totals.merge(self.stream.totals())

    def _frames(self) -> tuple[str, str]:
        self.run.frames = (self.stream.odom_frame, self.stream.body)
        return self.run.frames

    def _convert_ready(self, *, final: bool) -> None:
        horizon = self.odometry.track.horizon
        cut = self.pending.count if final else self.pending.ready(horizon)
        if cut == 0:
            return
        time_ns, ranges, sensor = self.pending.take(cut)
        poses, ok = self.odometry.track.at(time_ns)
        self.run.no_odometry += int(np.count_nonzero(~ok))
        keep_from = self.pending.oldest() if self.pending.count else int(time_ns[-1])
        self.odometry.track.trim(keep_from)
        if ok.any():
            self._fuse(time_ns[ok], ranges[ok], sensor[ok], poses[ok])

    def _fuse(
        self,
        time_ns: NDArray[np.int64],
        ranges: FloatArray,
        sensor: NDArray[np.int64],
        poses: FloatArray,
    ) -> None:
        run = self.run
        mounts = self.stream.mounts()[sensor]
        route = run.models.route(sensor, self.stream.sensors.frames)
        novelty = None
        if run.novelty is not None:
            novelty = run.novelty.weights(se2.compose(poses, mounts))
        compare = [
            (odom, _weighted(ev, ranges, route, novelty)) for ev, odom in run.compare.values()
        ]
        weights = _weights_of(run.network, novelty)
        if run.adaptation is None:
            probabilities, evidence = run.network.grids(ranges, route)
            batch = run.fusion.fuse(
                time_ns,
                ranges,
                poses,
                mounts,
                probabilities=probabilities,
                evidence=evidence,
                compare=compare,
                weights=weights,
            )
        else:
            batch = run.fusion.fuse(
                time_ns,
                ranges,
                poses,
                mounts,
                adaptation=run.adaptation,
                compare=compare,
                weights=weights,
            )
        run.converted += time_ns.size
        self._publish(time_ns, sensor, poses, batch)

    def _publish(
        self,
        time_ns: NDArray[np.int64],
        sensor: NDArray[np.int64],
        poses: FloatArray,
        batch: FusedBatch,
    ) -> None:
        """A fused batch's messages: each reading's sensor grid in its transducer's frame, the
        local maps, the odom maps due, ``odom`` → body on ``/tf`` (and ``map`` → ``odom`` once
        the ground truth places the odometry)."""
        run, grid = self.run, self.run.model.grid
        odom_frame, body = self._frames()
        known = run.truth.map_from_odom is not None
        run.truth.observe(time_ns, poses)
        if not known and run.truth.map_from_odom is not None:  # Foxglove overlays the truth
            first = np.array([time_ns[0]], dtype=np.int64)
            run.grids.transforms(
                TF_STATIC_TOPIC, first, run.truth.map_from_odom[None], MAP_FRAME, odom_frame
            )
        grids, res = run.grids, grid.resolution
        for index in np.unique(sensor).tolist():
            frame = self.stream.sensors.frames[index]
            pick = sensor == index
            run.first_reading.setdefault(frame, int(time_ns[pick][0]))
            run.per_sensor[frame] = run.per_sensor.get(frame, 0) + int(np.count_nonzero(pick))
            corner = np.full(2, -grid.half_extent)
            grids.grids(
                SENSOR_GRID_TOPIC,
                frame,
                time_ns[pick],
                batch.sensor_values[pick],
                resolution=res,
                origin=corner,
            )
        local = run.fusion.local.grid
        grids.grids(
            LOCAL_MAP_TOPIC,
            body,
            time_ns,
            batch.local_values,
            resolution=res,
            origin=np.full(2, local.origin),
        )
        _publish_maps(grids, odom_frame, time_ns, batch.maps, res)
        grids.transforms(TF_TOPIC, time_ns, poses, odom_frame, body)
        run.last_time_ns = int(time_ns[-1])


def _publish_maps(
    grids: GridsWriter,
    frame: str,
    time_ns: NDArray[np.int64],
    maps: list[tuple[int, NDArray[np.int8], FloatArray]],
    resolution: float,
) -> None:
    """The odom maps due, ``(reading, values (h, w), origin (2,) m)`` in order, each run of one
    size encoded as one batch."""
    for _, group in itertools.groupby(maps, key=lambda m: m[1].shape):
        run = list(group)
        grids.grids(
            MAP_TOPIC,
            frame,
            time_ns[[i for i, _, _ in run]],
            np.stack([values for _, values, _ in run]),
            resolution=resolution,
            origin=np.stack([origin for _, _, origin in run]),
        )


def _weights_of(evidence: RoutedEvidence, novelty: FloatArray | None) -> FloatArray | None:
    """The novelty weights (k,) for a model fused by the policy; None for a classical one."""
    return None if evidence.policy is None else novelty


def _weighted(
    evidence: RoutedEvidence,
    ranges: FloatArray,
    route: NDArray[np.int64],
    novelty: FloatArray | None,
) -> FloatArray:
    """A compared model's evidence (k, c, c), novelty-weighted when it is fused by the policy."""
    lo = evidence(ranges, route)
    weights = _weights_of(evidence, novelty)
    return lo if weights is None else lo * weights[:, None, None]


def _learned(model: TrainedModel, name: str) -> Predictor:
    """The model file's network or baseline ``name``."""
    models = model.models()
    if name not in models:
        raise InputError(f"{name}: the model file holds no such model (train it again)")
    return models[name]


def _base_rates(
    paths: list[Path],
    models: ModelSet,
    options: ConvertOptions,
    ring: Ring | None,
    progress: ProgressFn,
) -> dict[str, list[FloatArray | None]]:
    """Each model's mean sensor grid over the inputs' valid readings it serves (the first pass),
    per model of ``models``."""
    names = [n for n in (options.sensor_model, *options.compare) if n not in CLASSICAL]
    rates = {name: [BaseRate(_learned(m, name)) for m in models.models] for name in names}
    tree = StaticTree()

    def run(log: LogFile, report: ProgressFn) -> None:
        stream = LogStream(
            log,
            range_topic=options.range_topic,
            odom_topic=options.odom_topic,
            tree=tree,
            ring=ring,
            max_is_no_echo=options.max_is_no_echo,
            readings_only=True,
        )
        for window in stream.windows(report):
            readings = window.readings
            route = models.route(readings.sensor, stream.sensors.frames)
            for per_model in rates.values():
                for index, rate in enumerate(per_model):
                    rate.add(readings.range_m[route == index])

    read_logs(paths, run, strict=options.strict, totals=StreamTotals(), progress=progress)
    return {name: [rate.mean() for rate in per_model] for name, per_model in rates.items()}


def fusion_policy(model: TrainedModel, options: ConvertOptions) -> FusionPolicy | None:
    """How the learned models are fused: the model file's policy (``--temper`` overriding its
    temper) with ``fusion = "model"``, every cell at full weight with ``"plain"`` or a model file
    that has no policy (made before sonarcal recorded one)."""
    policy = model.fusion if options.fusion == "model" else None
    if policy is not None and options.temper is not None:
        policy = replace(policy, temper=options.temper)
    return policy


def _evidence(
    name: str,
    models: ModelSet,
    options: ConvertOptions,
    bases: dict[str, list[FloatArray | None]],
    predictor: Any = None,
    *,
    fused: bool = True,
) -> RoutedEvidence:
    """The evidence of sensor model ``name`` for every model of ``models`` (a classical model:
    plain log-odds with prior 0.5, see :mod:`sonarcal.maps.classical`; a learned one against its
    base rate in ``bases``, fused by its policy unless ``fused`` is False; ``predictor`` replaces
    the learned model, e.g. the adapted network)."""
    model = models.first
    if name in CLASSICAL:
        tuned = model.meta.get("tuned_cone")
        if name == "tuned-cone" and tuned is None:
            raise InputError(
                "tuned-cone: the model file holds no tuned cone (train it again with this sonarcal)"
            )
        cone = classical_model(name, model.grid, model.sensor.cone_width(), tuned=tuned)
        return RoutedEvidence([Evidence(cone, None)])
    base = bases.get(name, [None] * len(models.models))
    return RoutedEvidence(
        [
            Evidence(
                predictor or _learned(m, name),
                base[index],
                fusion_policy(m, options) if fused else None,
            )
            for index, m in enumerate(models.models)
        ]
    )


def _start(
    models: ModelSet,
    options: ConvertOptions,
    writer: LogWriter,
    bases: dict[str, list[FloatArray | None]],
    ring: Ring | None,
) -> ConvertRun:
    model = models.first
    policy = fusion_policy(model, options)

    def evidence(name: str, predictor: Any = None, *, fused: bool = True) -> RoutedEvidence:
        return _evidence(name, models, options, bases, predictor, fused=fused)

    adaptation = None
    network = evidence(options.sensor_model)
    if options.adapt:
        copy = _copy_network(model.network)
        adaptation = Adaptation(
            copy,
            evidence("network", copy, fused=False).parts[0],
            options.adapt_settings(),
            sensor_grid=model.grid,
            local_cells=options.map_cells,
            map_evidence=evidence("network", copy).parts[0],
        )
    res = model.grid.resolution
    compare = {
        name: (evidence(name), OdomMap(res, max_cells=options.max_map_cells))
        for name in options.compare
    }
    fusion = MapFusion(
        model.grid,
        options.map_cells,
        max_odom_cells=options.max_map_cells,
        map_period_ns=round(options.map_period_s * 1e9),
    )
    novelty = ReadingNovelty.of_policy(policy, model.grid, model.sensor.cone_width())
    return ConvertRun(
        model,
        options,
        GridsWriter(writer),
        fusion,
        network,
        compare,
        adaptation,
        novelty,
        models,
        ring=ring,
    )


def convert_logs(
    paths: list[Path],
    model: TrainedModel | ModelSet,
    output: Path,
    options: ConvertOptions,
    *,
    force: bool,
    npz: Path | None = None,
    progress: ProgressFn = no_progress,
) -> ConvertResult:
    """Convert ``paths`` (one recording, in order) into the grids file ``output``.

    Args:
        paths: logs (MCAP files, rosbag2 folders or ROS 1 bags).
        model: the trained model (not modified; ``adapt`` works on a copy), or several, each
            serving its own transducers (:class:`~sonarcal.maps.serving.ModelSet`).
        output: the grids MCAP to write (atomically).
        options: the flags.
        force: overwrite existing outputs.
        npz: also write the final maps as arrays here.
        progress: bytes read (twice the inputs with the default reading prior).

    Raises:
        LogError: an input is not a log, lacks a topic, holds no valid reading, has a
            transducer none of several models serves, or (with ``strict``) is damaged.
        InputError: ``adapt`` with several models.
        ConfigError: ``options.ring`` is neither built in nor a valid ring file.
        OutputError: an output exists (without ``force``) or cannot be written.
    """
    models = model if isinstance(model, ModelSet) else ModelSet.of([model], ["the model"])
    if options.adapt and len(models.models) > 1:
        raise InputError("--adapt adapts one model: give one --model, not one per transducer")
    read = [*paths, *files_named(options.ring)]
    check_output(output, force=force, inputs=read)
    if npz is not None:
        check_output(npz, force=force, inputs=read)
    passes = 2 if options.reading_prior == "readings" else 1
    ring = load_ring(options.ring) if options.ring else None
    bases: dict[str, list[FloatArray | None]] = {}
    if options.reading_prior == "readings":
        bases = _base_rates(paths, models, options, ring, _pass(progress, 0, passes, "base rates"))
    with (
        atomic_output(output, force=force) as tmp,
        tmp.open("wb") as stream,
        LogWriter(stream) as writer,
    ):
        writer.metadata("sonarcal", grids_metadata(paths, models.first, options))
        run = _start(models, options, writer, bases, ring)

        def convert(log: LogFile, report: ProgressFn) -> None:
            _note_order(log, run)
            _LogConversion(log, run).convert(report)

        read_logs(
            paths,
            convert,
            strict=options.strict,
            totals=run.totals,
            progress=_pass(progress, passes - 1, passes, "converting"),
        )
        _require_readings(run, paths, options)
        _finish(run)
    summary, warnings = run_summary(run, output)
    if npz is not None:
        write_npz(npz, map_arrays(run), maps_meta(run, summary), force=force)
    adapted = adapted_model(run, paths) if run.adaptation is not None else None
    return ConvertResult(summary, warnings, adapted)


def _note_order(log: LogFile, run: ConvertRun) -> None:
    """Note an input that starts before the readings already fused end: split files out of time
    order, or another recording (convert fuses its inputs in the order given, as one)."""
    span = log.time_range()
    if span is None or run.last_time_ns is None or span[0] >= run.last_time_ns:
        return
    run.notes.append(
        f"{log.path} starts {(run.last_time_ns - span[0]) / 1e9:,.1f} s before the last reading "
        "of the inputs before it: convert fuses its inputs in the order given, as one recording "
        "(give a split recording's files in time order, and other recordings to other runs)"
    )


def _pass(progress: ProgressFn, index: int, passes: int, status: str) -> ProgressFn:
    """Progress of pass ``index`` of ``passes`` over the inputs, as a part of the whole run."""

    def report(done: float, total: float, _status: str = "") -> None:
        progress(index * total + done, float(passes) * total, status)

    return report


def _require_readings(run: ConvertRun, paths: list[Path], options: ConvertOptions) -> None:
    """Raises LogError if no reading was converted."""
    if run.converted == 0:
        inputs = ", ".join(map(str, paths))
        topics = options.range_topic
        topics = topics if isinstance(topics, str) else ", ".join(topics)
        raise LogError(
            f"no reading of {topics} could be converted in {inputs} "
            "(no valid readings, or none with odometry)"
        )


def _finish(run: ConvertRun) -> None:
    """The odom map once more at the end; on ``/tf_static`` the mount of every sensor frame no
    transform of the inputs placed (a ring transducer's pose, else the identity), stamped at
    its first reading, so that viewers place its sensor grids."""
    grids, res = run.grids, run.model.grid.resolution
    last = np.array([run.last_time_ns], dtype=np.int64)
    values, origin = run.fusion.map_values()
    grids.grids(MAP_TOPIC, run.frames[0], last, values[None], resolution=res, origin=origin)
    for frame, mount in sorted(run.totals.untransformed.items()):
        time_ns = np.array([run.first_reading.get(frame, run.last_time_ns)], dtype=np.int64)
        grids.transforms(TF_STATIC_TOPIC, time_ns, mount[None], run.frames[1], frame)
    grids.flush()
