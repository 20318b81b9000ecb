"""What ``sonarcal plot`` draws, from files: one :class:`PlotRequest` in, a Figure out.

The adapter between the files (model, samples, log, grids) and the pure figures of
:mod:`sonarcal.report.figures`. The kind of figure follows from the request: ``model`` (the paper's
figure 4), ``reliability`` (needs samples), ``curve`` (the model's training curve), ``world`` (a
simulated log) or ``map`` (a grids file).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..core.samples import load_samples
from ..errors import InputError
from ..models.modelfile import TrainedModel, load_model
from ..models.served import served_samples
from .plotsummary import (
    CurveShown,
    Kind,
    MapShown,
    ModelShown,
    PlotSummary,
    ReliabilityShown,
    Shown,
    WorldShown,
)
from .size import DEFAULT_SIZE, FigureSize
from .views import read_grids, read_world

if TYPE_CHECKING:
    from matplotlib.figure import Figure

KINDS: tuple[Kind, ...] = ("model", "reliability", "curve", "world", "map")
DEFAULT_RANGES = (0.5, 1.0, 1.5, 2.0, 2.5)


MAX_PANELS = 12  # columns of the model figure (the paper's figure 4 has 5)


@dataclass(frozen=True)
class PlotRequest:
    """What to draw (the flags of ``sonarcal plot``).

    ``ranges`` None: :data:`DEFAULT_RANGES` within the model's limits. ``no_echo``: add the
    no-echo panel to the model figure.
    """

    kind: Kind | None = None
    model: Path | None = None
    ranges: tuple[float, ...] | None = None
    compare: tuple[str, ...] = ()
    no_echo: bool = True
    samples: Path | None = None
    log: Path | None = None
    grids: Path | None = None
    world: int = 0
    robot_radius: float = 0.25
    size: FigureSize = DEFAULT_SIZE

    def resolved_kind(self) -> Kind:
        """The kind asked for, else the one the inputs imply (grids, log, samples, model)."""
        if self.kind is not None:
            return self.kind
        if self.grids is not None:
            return "map"
        if self.log is not None:
            return "world"
        if self.samples is not None:
            return "reliability"
        return "model"


_USES: dict[str, tuple[str, ...]] = {  # the flags each kind of figure reads
    "model": ("model", "ranges", "compare", "no_echo", "robot_radius"),
    "reliability": ("model", "samples"),
    "curve": ("model",),
    "world": ("log", "world", "robot_radius"),
    "map": ("grids",),
}
_FLAGS = {  # a request field and its flag
    "model": "MODEL.npz",
    "ranges": "--ranges",
    "compare": "--compare",
    "no_echo": "--hide-no-echo",
    "samples": "--samples",
    "log": "--log",
    "grids": "--grids",
    "world": "--world",
    "robot_radius": "--robot-radius",
}


def unused_flags(request: PlotRequest) -> list[str]:
    """The flags given that the figure drawn does not read (said, not silently ignored)."""
    uses = _USES[request.resolved_kind()]
    unset = {f.name: f.default for f in fields(PlotRequest)}  # the value of a flag not given
    return [
        flag
        for name, flag in _FLAGS.items()
        if name not in uses and getattr(request, name) != unset[name]
    ]


def parse_ranges(text: str) -> tuple[float, ...]:
    """``"0.5,1,inf"`` → (0.5, 1.0, inf); anything else is an :class:`InputError`."""
    out = []
    for part in filter(None, (item.strip() for item in text.split(","))):
        try:
            value = float(part)
        except ValueError as err:
            raise InputError(f"--ranges: {part!r} is not a number (metres, or inf)") from err
        if math.isnan(value):
            raise InputError("--ranges: NaN is not a reading")
        out.append(value)
    if not out:
        raise InputError("--ranges: give at least one range, e.g. 0.5,1.0,1.5")
    return tuple(out)


def panel_ranges(model: TrainedModel, request: PlotRequest) -> tuple[float, ...]:
    """The readings of the model figure's columns, checked against the model's limits."""
    lo, hi = model.sensor.min_range, model.sensor.max_range
    if request.ranges is None:
        chosen = [s for s in DEFAULT_RANGES if lo <= s <= hi]
        if not chosen:
            chosen = np.linspace(lo, hi, 7)[1:-1].round(2).tolist()
    else:
        chosen = list(request.ranges)
        outside = [s for s in chosen if math.isfinite(s) and not lo <= s <= hi]
        if outside:
            raise InputError(
                f"--ranges {', '.join(f'{s:g}' for s in outside)} m lie outside the model's "
                f"sensor limits [{lo:g}, {hi:g}] m; the model has not seen such readings"
            )
    if not request.no_echo and math.inf in chosen:
        raise InputError(
            "--ranges asks for the no-echo (inf) panel that --hide-no-echo leaves out: give one"
        )
    if request.no_echo and math.inf not in chosen:
        chosen.append(math.inf)
    if len(chosen) > MAX_PANELS:
        raise InputError(
            f"--ranges: {len(chosen)} panels (no-echo included) are more than a figure shows "
            f"legibly; give at most {MAX_PANELS}"
        )
    return tuple(chosen)


def _need_model(request: PlotRequest, kind: Kind) -> TrainedModel:
    if request.model is None:
        raise InputError(f"a {kind} figure needs a MODEL.npz")
    return load_model(request.model)


def _model_figure(request: PlotRequest) -> tuple[Figure, ModelShown]:
    from .figures import model_figure  # noqa: PLC0415 (matplotlib only when drawing)

    model = _need_model(request, "model")
    ranges = panel_ranges(model, request)
    fig = model_figure(
        model,
        ranges=ranges,
        compare=request.compare,
        robot_radius=request.robot_radius,
        size=request.size,
    )
    return fig, ModelShown(ranges=ranges, rows=("network", *request.compare))


def _reliability_figure(request: PlotRequest) -> tuple[Figure, ReliabilityShown]:
    model = _need_model(request, "reliability")
    if request.samples is None:
        raise InputError("a reliability figure needs --samples SAMPLES.npz to score on")
    from .figures import calibration, reliability_figure  # noqa: PLC0415 (matplotlib only when drawing)

    name = request.model.name if request.model else "model"
    samples, notes = served_samples(load_samples(request.samples), model, name)
    cal = calibration(model, samples)
    fig = reliability_figure(
        cal,
        title=f"{name} on "
        f"{request.samples.name}: {cal.n_samples:,} samples, {cal.n_labels:,} labelled cells",
        size=request.size,
    )
    brier = {name: _finite(values) for name, values in cal.brier.items()}
    return fig, ReliabilityShown(samples=str(request.samples), brier=brier, notes=tuple(notes))


def _curve_figure(request: PlotRequest) -> tuple[Figure, CurveShown]:
    model = _need_model(request, "curve")
    steps = model.meta.get("training_curve", {}).get("step", [])
    from .figures import curve_figure  # noqa: PLC0415 (matplotlib only when drawing)

    return curve_figure(model.meta, size=request.size), CurveShown(steps=len(steps))


def _world_figure(request: PlotRequest) -> tuple[Figure, WorldShown]:
    if request.log is None:
        raise InputError("a world figure needs --log LOG.mcap (a log written by simulate)")
    view = read_world(request.log, index=request.world)
    from .figures import world_figure  # noqa: PLC0415 (matplotlib only when drawing)

    fig = world_figure(view, robot_radius=request.robot_radius, size=request.size)
    return fig, WorldShown(
        log=str(request.log),
        world=view.index,
        readings=view.readings,
        collisions=len(view.collisions),
        damage=view.damage.notes,
        data_lost=view.damage.data_lost,
    )


def _map_figure(request: PlotRequest) -> tuple[Figure, MapShown]:
    if request.grids is None:
        raise InputError("a map figure needs --grids GRIDS.mcap (written by convert)")
    grids = read_grids(request.grids)
    from .figures import map_figure  # noqa: PLC0415 (matplotlib only when drawing)

    fig = map_figure(grids.fused, grids.truth, truth_pose=grids.truth_pose, size=request.size)
    return fig, MapShown(
        grids=str(request.grids),
        maps=grids.maps,
        fused=grids.fused.stats(),
        ground_truth=grids.truth is not None,
        aligned=grids.truth_pose is not None,
        damage=grids.damage.notes,
        data_lost=grids.damage.data_lost,
    )


_BUILDERS: dict[Kind, Callable[[PlotRequest], tuple[Figure, Shown]]] = {
    "model": _model_figure,
    "reliability": _reliability_figure,
    "curve": _curve_figure,
    "world": _world_figure,
    "map": _map_figure,
}


def build_figure(request: PlotRequest) -> tuple[Figure, Kind, Shown]:
    """The figure a request asks for, its kind and what it shows.

    Raises:
        InputError, LogError: a missing or unreadable input, or inputs that do not fit the kind.
    """
    kind = request.resolved_kind()
    fig, shown = _BUILDERS[kind](request)
    return fig, kind, shown


def draw(request: PlotRequest, output: Path, *, force: bool) -> PlotSummary:
    """Build the figure and write it to ``output`` (see :func:`build_figure`); its summary."""
    from .figures import save_figure  # noqa: PLC0415 (matplotlib only when drawing)

    figure, kind, shown = build_figure(request)
    width, height = figure.get_size_inches()
    summary = PlotSummary(
        output=str(output),
        kind=kind,
        shown=shown,
        width_px=round(width * figure.dpi),
        height_px=round(height * figure.dpi),
        dpi=figure.dpi,
    )
    save_figure(figure, output, force=force)
    return summary


def _finite(values: np.ndarray) -> list[float | None]:
    return [v if math.isfinite(v) else None for v in values.tolist()]
