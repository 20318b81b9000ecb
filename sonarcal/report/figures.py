"""The figures of ``sonarcal plot``: pure functions from models and arrays to matplotlib Figures.

No pyplot, no global state, no file reading: each function builds a
:class:`~matplotlib.figure.Figure` on an Agg canvas of a fixed size in inches at a fixed DPI (a PNG
is exactly ``width·dpi × height·dpi`` pixels), and :func:`save_figure` writes it deterministically
(no timestamps, a fixed SVG hash salt: the same figure gives the same bytes). Probabilities share
one sequential scale from 0 (black) to 1 (pale yellow), the prior 0.5 marked on the colour bar;
maps use the ``nav_msgs/OccupancyGrid`` grey scale (white free, black occupied) with unknown cells
pale blue. Each panel's Axes carries a label (``Axes.get_label()``) naming what it shows, so callers
and tests can find it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.patches import Arc, Circle
from matplotlib.transforms import Affine2D
from numpy.typing import NDArray

from .._version import __version__
from ..core import se2
from ..core.outputs import atomic_output
from ..errors import InputError
from ..models.baselines import PRIOR
from ..models.evaluation import range_bin_index, range_bins
from ..models.metrics import ECE_BINS, ScoreAccumulator
from ..models.modelfile import TrainedModel
from .size import DEFAULT_SIZE, FigureSize
from .views import OccupancyMap, WorldView

FloatArray = NDArray[np.float64]

PROBABILITY_CMAP = "magma"  # sequential: the faint far bundles stay visible (a diverging scale
# centred on 0.5 draws p = 0.35 almost white)
MAP_CMAP = "gray_r"
UNKNOWN_COLOUR = "#c9d9ea"
OUTLINE = "#9ecae1"  # robot, sensor and reading arc over the probabilities
MODEL_COLOURS = {
    "network": "#d62728",
    "gaussian": "#1f77b4",
    "histogram": "#2ca02c",
    "base_rate": "#9467bd",
    "prior": "#7f7f7f",
}
_SPARE_COLOURS = ("#ff7f0e", "#8c564b", "#e377c2", "#bcbd22", "#17becf")  # tab10's others


def model_colour(name: str, names: list[str]) -> str:
    """The colour a model is drawn in: its own, or one of the spare ones, by its place among
    ``names`` without one (no two models of a figure alike)."""
    if name in MODEL_COLOURS:
        return MODEL_COLOURS[name]
    others = [n for n in names if n not in MODEL_COLOURS]
    return _SPARE_COLOURS[others.index(name) % len(_SPARE_COLOURS)]


FORMATS = ("png", "svg", "pdf")
_CHUNK = 4096


def _figure(size: FigureSize, width: float, height: float) -> Figure:
    fig = Figure(figsize=size.resolve(width, height), dpi=size.dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: Path, *, force: bool) -> None:
    """Write ``fig`` to ``path`` (``.png``, ``.svg`` or ``.pdf``) atomically and reproducibly.

    Raises:
        InputError: another suffix. OutputError: the file exists (without force) or cannot be made.
    """
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise InputError(f"{path}: the figure's name must end in .png, .svg or .pdf")
    software = f"sonarcal {__version__} (matplotlib {mpl.__version__})"
    metadata: dict[str, Any] = {"Software": software}
    if fmt == "svg":
        metadata = {"Creator": software, "Date": None}
    elif fmt == "pdf":
        metadata = {"Creator": software, "Producer": software, "CreationDate": None}
    with (
        mpl.rc_context({"svg.hashsalt": "sonarcal", "pdf.compression": 6}),
        atomic_output(path, force=force) as tmp,
    ):
        fig.savefig(tmp, format=fmt, dpi=fig.dpi, metadata=metadata)


def _panel_title(s: float) -> str:
    if s == math.inf:
        return "no echo (+inf)"
    if s == -math.inf:
        return "too close (−inf)"
    return f"s = {s:.2f} m"


def model_figure(
    model: TrainedModel,
    *,
    ranges: Sequence[float],
    compare: Sequence[str] = (),
    robot_radius: float = 0.25,
    title: str | None = None,
    size: FigureSize = DEFAULT_SIZE,
) -> Figure:
    """The paper's figure 4: ``P(cell occupied | s)`` in the sensor grid, one panel per reading.

    Args:
        model: a trained model.
        ranges: readings (metres; ``inf`` for the no-echo panel), one column each.
        compare: baselines (``gaussian``, ``histogram``, ``prior``) drawn in rows beneath.
        robot_radius: radius of the robot outline drawn around the sensor, metres (0: none);
            the outline assumes the sensor at the robot's centre.
        title: the figure's title (default: what the model was trained on).

    Axes labels: ``"<row> s=<range>"``, e.g. ``"network s=1.50"``, ``"gaussian s=inf"``.
    """
    rows = ["network", *compare]
    s = _model_readings(model, ranges, compare)
    models = model.models()
    grids = {name: models[name].predict(s) for name in rows}
    half = model.grid.half_extent
    fig = _figure(size, 2.0 * len(s) + 1.0, 2.15 * len(rows) + 0.5)
    axes = fig.subplots(len(rows), len(s), squeeze=False, sharex=True, sharey=True)
    norm = Normalize(0.0, 1.0)  # one scale shared by every panel and the colour bar
    image = None
    fov = model.sensor.field_of_view
    for r, name in enumerate(rows):
        for c, reading in enumerate(s.tolist()):
            ax: Axes = axes[r, c]
            ax.set_label(f"{name} s={'inf' if reading == math.inf else f'{reading:.2f}'}")
            image = _model_panel(
                ax,
                grids[name][c],
                reading,
                norm=norm,
                half=half,
                fov=fov,
                robot_radius=robot_radius,
            )
            _frame_model_panel(
                ax, name, reading, top=r == 0, left=c == 0, bottom=r == len(rows) - 1
            )
    assert image is not None
    _probability_bar(fig, image, axes)
    fig.suptitle(_model_title(model) if title is None else title, fontsize=11)
    return fig


def _model_readings(
    model: TrainedModel, ranges: Sequence[float], compare: Sequence[str]
) -> FloatArray:
    """The readings of :func:`model_figure`'s columns, after checking ``compare`` names baselines
    of ``model`` and ``ranges`` is not empty (:class:`InputError` otherwise)."""
    unknown = [name for name in compare if name not in model.baselines]
    if unknown:
        raise InputError(
            f"no baseline named {', '.join(unknown)}; choose from {', '.join(model.baselines)}"
        )
    if not ranges:
        raise InputError("give at least one range to plot")
    return np.asarray(ranges, dtype=np.float64)


def _frame_model_panel(
    ax: Axes, name: str, reading: float, *, top: bool, left: bool, bottom: bool
) -> None:
    """Title a panel of the top row with its reading, label the left column's y axes with their
    row's model and the bottom row's x axes."""
    if top:
        ax.set_title(_panel_title(reading), fontsize=10)
    if left:
        ax.set_ylabel(f"{name}\ny [m]")
    if bottom:
        ax.set_xlabel("x [m]")


def _probability_bar(fig: Figure, image: AxesImage, axes: Any) -> None:
    """The colour bar of :func:`model_figure`'s probabilities beside ``axes``, the prior marked."""
    bar = fig.colorbar(image, ax=axes, shrink=0.9, pad=0.02)
    bar.set_label("P(cell occupied | s)")
    bar.ax.axhline(PRIOR, color="0.2", lw=0.8)
    bar.set_ticks([0.0, 0.25, PRIOR, 0.75, 1.0], labels=["0", "0.25", "0.5 prior", "0.75", "1"])


def _model_panel(
    ax: Axes,
    grid: FloatArray,
    reading: float,
    *,
    norm: Normalize,
    half: float,
    fov: float,
    robot_radius: float,
) -> AxesImage:
    """One panel of :func:`model_figure`: a grid of probabilities, the robot, the echo's arc."""
    image = ax.imshow(
        grid,
        origin="lower",
        extent=(-half, half, -half, half),
        cmap=mpl.colormaps[PROBABILITY_CMAP],
        norm=norm,
        interpolation="nearest",
    )
    if robot_radius > 0:
        ax.add_patch(Circle((0.0, 0.0), robot_radius, fill=False, lw=1.0, ec=OUTLINE))
    ax.plot([0.0], [0.0], marker=">", ms=5, color=OUTLINE, ls="none")
    if math.isfinite(reading) and math.isfinite(fov) and reading < half * math.sqrt(2):
        deg = math.degrees(fov) / 2
        ax.add_patch(
            Arc(
                (0, 0),
                2 * reading,
                2 * reading,
                theta1=-deg,
                theta2=deg,
                lw=0.8,
                ls="--",
                color=OUTLINE,
            )
        )
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    return image


def _model_title(model: TrainedModel) -> str:
    n = model.meta.get("network", {}).get("n_train")  # what the network was fitted on
    grid = model.grid
    return (
        f"Learned inverse sensor model ({grid.cells}×{grid.cells} cells of "
        f"{grid.resolution:g} m"
        + (f", {n:,} training samples" if isinstance(n, int) else "")
        + "); sensor at the centre, aimed right"
    )


@dataclass(frozen=True)
class Calibration:
    """Reliability and per-range-bin scores of each model on a samples set.

    ``count``, ``mean_p``, ``frequency``: per model (ECE_BINS,) labelled cells, mean predicted
    probability and observed hit frequency in each probability bin (NaN where empty).
    ``bins``: the range bins' names; ``brier``: per model (bins,) Brier score (NaN: no labels).
    """

    count: dict[str, FloatArray]
    mean_p: dict[str, FloatArray]
    frequency: dict[str, FloatArray]
    bins: list[str]
    bin_labels: FloatArray
    brier: dict[str, FloatArray]
    n_samples: int
    n_labels: int


def calibration(model: TrainedModel, samples: Any) -> Calibration:
    """Score every model of ``model`` on ``samples`` (a :class:`~sonarcal.core.samples.Samples`)."""
    if samples.grid != model.grid:
        raise InputError(
            f"the samples' grid ({samples.grid.cells} cells of {samples.grid.resolution} m) "
            f"differs from the model's ({model.grid.cells} of {model.grid.resolution} m)"
        )
    if samples.n_labels == 0:
        raise InputError("the samples hold no labelled cells; nothing to score")
    models = model.models()
    bins = range_bins(model.sensor)
    acc = {name: ScoreAccumulator(len(bins)) for name in models}
    for start in range(0, len(samples), _CHUNK):
        ranges = samples.ranges[start : start + _CHUNK]
        labels = samples.labels[start : start + _CHUNK]
        groups = range_bin_index(ranges, model.sensor)
        for name, predictor in models.items():
            acc[name].add(predictor.predict(ranges), labels, groups)
    count, mean_p, frequency, brier = {}, {}, {}, {}
    with np.errstate(invalid="ignore", divide="ignore"):
        for name, a in acc.items():
            n = a.bin_count.sum(axis=0)
            count[name] = n
            mean_p[name] = np.where(n > 0, a.bin_p.sum(axis=0) / n, np.nan)
            frequency[name] = np.where(n > 0, a.bin_y.sum(axis=0) / n, np.nan)
            brier[name] = np.where(a.count > 0, a.squared / a.count, np.nan)
    first = next(iter(acc.values()))
    return Calibration(
        count,
        mean_p,
        frequency,
        [span.range for span in bins],
        first.count.copy(),
        brier,
        len(samples),
        samples.n_labels,
    )


def reliability_figure(
    cal: Calibration, *, title: str | None = None, size: FigureSize = DEFAULT_SIZE
) -> Figure:
    """Reliability diagram (observed hit frequency against predicted probability) and Brier per
    range bin, for every model. Axes labels: ``"reliability"``, ``"counts"``, ``"brier"``."""
    fig = _figure(size, 11.0, 4.8)
    grid = fig.add_gridspec(2, 2, height_ratios=(3, 1), width_ratios=(1, 1.25))
    ax = fig.add_subplot(grid[0, 0])
    ax.set_label("reliability")
    counts = fig.add_subplot(grid[1, 0], sharex=ax)
    counts.set_label("counts")
    bars = fig.add_subplot(grid[:, 1])
    bars.set_label("brier")
    _draw_reliability(ax, counts, cal)
    _draw_brier(bars, cal)
    fig.suptitle(
        title or f"Calibration on {cal.n_samples:,} samples, {cal.n_labels:,} labelled cells",
        fontsize=11,
    )
    return fig


def _draw_reliability(ax: Axes, counts: Axes, cal: Calibration) -> None:
    """Each model's mean predicted probability against its observed hit frequency per
    probability bin (``ECE_BINS`` bins over [0, 1]) on ``ax``, beside the diagonal; the labelled
    cells in each bin as bars on a log scale on ``counts`` (sharing ``ax``'s x axis)."""
    ax.plot([0, 1], [0, 1], ls="--", color="0.5", lw=1, label="perfectly calibrated")
    edges = np.linspace(0.0, 1.0, ECE_BINS + 1)
    names = list(cal.count)
    width = 1.0 / ECE_BINS / (len(names) + 1)
    for k, name in enumerate(names):
        colour = model_colour(name, names)
        ok = cal.count[name] > 0
        ax.plot(
            cal.mean_p[name][ok],
            cal.frequency[name][ok],
            marker="o",
            ms=4,
            lw=1.5,
            color=colour,
            label=name,
        )
        counts.bar(
            edges[:-1] + (k + 0.5) * width, cal.count[name], width=width, color=colour, align="edge"
        )
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_ylabel("observed hit frequency")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("reliability (labelled cells)", fontsize=10)
    counts.set_yscale("log")
    counts.set_xlabel("predicted P(cell occupied | s)")
    counts.set_ylabel("cells")
    counts.set_xticks(edges[::2])


def _draw_brier(bars: Axes, cal: Calibration) -> None:
    """Each model's Brier score per range bin as grouped bars on ``bars`` (a bin without labels
    at 0), each bin labelled with its labelled cells."""
    x = np.arange(len(cal.bins))
    names = list(cal.count)
    bar_width = 0.8 / len(names)
    for k, name in enumerate(names):
        values = np.nan_to_num(cal.brier[name], nan=0.0)
        bars.bar(
            x - 0.4 + (k + 0.5) * bar_width,
            values,
            width=bar_width,
            color=model_colour(name, names),
            label=name,
        )
    bars.set_xticks(
        x,
        [f"{b}\n{int(n):,} cells" for b, n in zip(cal.bins, cal.bin_labels, strict=True)],
        fontsize=7,
    )
    bars.set_ylabel("Brier score (lower is better)")
    bars.set_title("Brier score per range bin", fontsize=10)
    bars.legend(fontsize=8)


def curve_figure(
    meta: Mapping[str, Any], *, title: str | None = None, size: FigureSize = DEFAULT_SIZE
) -> Figure:
    """The training curve in a model's ``meta``: training and validation loss per step, with the
    baselines' validation Brier scores as lines. Axes label: ``"curve"``."""
    curve = meta.get("training_curve") or {}
    steps = np.asarray(curve.get("step", []), dtype=np.float64)
    if steps.size == 0:
        raise InputError("the model's meta holds no training curve")

    def values(key: str) -> FloatArray:
        raw = curve.get(key) or []
        return np.array([np.nan if v is None else v for v in raw], dtype=np.float64)

    train, validation = values("train_loss"), values("validation_loss")
    fig = _figure(size, 7.0, 4.2)
    ax = fig.add_subplot()
    ax.set_label("curve")
    ax.plot(steps, train, marker=".", color="0.35", label="training loss (squared error)")
    if np.isfinite(validation).any():
        ax.plot(
            steps,
            validation,
            marker=".",
            color=MODEL_COLOURS["network"],
            label="validation Brier (network)",
        )
        best = int(np.nanargmin(validation))
        ax.plot(
            steps[best],
            validation[best],
            marker="o",
            ms=9,
            mfc="none",
            color=MODEL_COLOURS["network"],
            label=f"kept: step {steps[best]:g}",
        )
    scores = (meta.get("scores") or {}).get("validation") or {}
    for name in ("gaussian", "histogram"):
        score = (scores.get(name) or {}).get("brier")
        if score is not None:
            ax.axhline(
                score, ls="--", lw=1, color=MODEL_COLOURS[name], label=f"validation Brier ({name})"
            )
    optimizer = ((meta.get("network") or {}).get("hyper_parameters") or {}).get("optimizer")
    ax.set_xlabel("epoch" if optimizer == "delta" else "step (width update)")
    ax.set_ylabel("loss per labelled cell")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle(title or f"Training curve ({optimizer or 'unknown'} optimiser)", fontsize=11)
    return fig


def _placement(grid: OccupancyMap, pose: FloatArray | None) -> Affine2D:
    """From the grid's cell-corner coordinates (metres from cell (0, 0)) to the axes' frame."""
    placement = se2.compose(np.zeros(3) if pose is None else pose, grid.origin)
    return Affine2D().rotate(float(placement[2])).translate(*placement[:2].tolist())


def _draw_map(ax: Axes, grid: OccupancyMap, pose: FloatArray | None = None) -> FloatArray:
    """Draw an occupancy grid in its frame, or moved by ``pose`` (its frame's pose in the axes'
    frame). Returns the box (2, 2) ``[[x0, y0], [x1, y1]]`` of its known cells, metres."""
    cmap = mpl.colormaps[MAP_CMAP].with_extremes(bad=UNKNOWN_COLOUR)
    width, height = grid.size_m
    image = ax.imshow(
        grid.probabilities(),
        origin="lower",
        extent=(0.0, width, 0.0, height),
        cmap=cmap,
        norm=Normalize(0.0, 1.0),
        interpolation="nearest",
    )
    transform = _placement(grid, pose)
    image.set_transform(transform + ax.transData)
    ax.set_aspect("equal")
    rows, cols = np.nonzero(grid.data >= 0)
    if rows.size == 0:
        rows, cols = np.array([0, grid.height - 1]), np.array([0, grid.width - 1])
    box = np.array([[cols.min(), rows.min()], [cols.max() + 1, rows.max() + 1]], dtype=np.float64)
    corners = np.array([[box[i, 0], box[j, 1]] for i in (0, 1) for j in (0, 1)])
    placed = transform.transform(corners * grid.resolution)
    return np.array([placed.min(axis=0), placed.max(axis=0)])


def _set_limits(ax: Axes, box: FloatArray, margin: float = 0.5) -> None:
    ax.set_xlim(box[0, 0] - margin, box[1, 0] + margin)
    ax.set_ylim(box[0, 1] - margin, box[1, 1] + margin)


def world_figure(
    view: WorldView,
    *,
    robot_radius: float = 0.25,
    title: str | None = None,
    size: FigureSize = DEFAULT_SIZE,
) -> Figure:
    """A simulated world (its ground-truth map), the true paths and the collisions in it.
    Axes label: ``"world"``."""
    w, h = view.truth.size_m
    fig = _figure(size, min(12.0, 2.0 + 7.0 * w / max(h, 1e-9) * 0.8), 7.0 * 0.8 + 0.6)
    ax = fig.add_subplot()
    ax.set_label("world")
    _set_limits(ax, _draw_map(ax, view.truth), margin=0.2)
    ax.add_collection(
        LineCollection(view.paths, lw=0.6, color="#1f77b4", alpha=0.55, label="true paths")
    )
    if view.collisions.size:
        ax.plot(
            view.collisions[:, 0],
            view.collisions[:, 1],
            ls="none",
            marker="x",
            ms=4,
            color="#d62728",
            label=f"{len(view.collisions):,} collisions",
        )
    if view.paths and robot_radius > 0:
        ax.add_patch(
            Circle(
                tuple(view.paths[0][0]),
                robot_radius,
                fill=False,
                color="#ff7f0e",
                lw=1.2,
                label="the robot, at the start",
            )
        )
    if view.collisions.size or view.paths:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_xlabel("x [m] (map)")
    ax.set_ylabel("y [m] (map)")
    fig.suptitle(
        title
        or f"World {view.index + 1} of {view.worlds}: {w:.1f} m × {h:.1f} m, "
        f"{view.readings:,} readings",
        fontsize=11,
    )
    return fig


def map_figure(
    fused: OccupancyMap,
    truth: OccupancyMap | None,
    *,
    truth_pose: FloatArray | None = None,
    title: str | None = None,
    size: FigureSize = DEFAULT_SIZE,
) -> Figure:
    """The fused map beside the ground truth.

    With ``truth_pose`` (the truth frame's pose in the fused map's frame) both panels are in the
    fused map's frame with the same limits, and the truth's obstacles are outlined in red on the
    fused map; without it each panel is in its own frame. Axes labels: ``"fused"``, ``"truth"``.
    """
    panels = 1 if truth is None else 2
    aligned = truth is not None and truth_pose is not None
    fig = _figure(size, 5.5 * panels + 0.8, 5.6)
    axes = fig.subplots(1, panels, squeeze=False, sharex=aligned, sharey=aligned)[0]
    ax = axes[0]
    box = _draw_fused_panel(ax, fused)
    if truth is not None:
        frame = fused.frame if aligned else truth.frame
        truth_box = _draw_truth_panel(axes[1], truth, truth_pose, frame=frame, aligned=aligned)
        if aligned:
            box = np.array([np.minimum(box[0], truth_box[0]), np.maximum(box[1], truth_box[1])])
            _outline_obstacles(ax, truth, truth_pose)
        else:
            _set_limits(axes[1], truth_box)
    _set_limits(ax, box)
    cmap = mpl.colormaps[MAP_CMAP]
    bar = fig.colorbar(mpl.cm.ScalarMappable(Normalize(0, 1), cmap), ax=list(axes), shrink=0.8)
    bar.set_label("P(occupied) (pale blue: unknown)")
    fig.suptitle(
        title
        or "Fused occupancy map and the ground truth"
        + (" (its obstacles outlined in red on the map)" if aligned else ""),
        fontsize=11,
    )
    return fig


def _draw_fused_panel(ax: Axes, fused: OccupancyMap) -> FloatArray:
    """The ``"fused"`` panel of :func:`map_figure`: the map in its frame, titled with its topic,
    frame and cells. Returns the box of its known cells (see :func:`_draw_map`)."""
    ax.set_label("fused")
    box = _draw_map(ax, fused)
    ax.set_title(
        f"fused map {fused.topic} ({fused.frame}), {fused.width}×{fused.height} cells "
        f"of {fused.resolution:g} m",
        fontsize=9,
    )
    ax.set_xlabel(f"x [m] ({fused.frame})")
    ax.set_ylabel(f"y [m] ({fused.frame})")
    return box


def _draw_truth_panel(
    ax: Axes, truth: OccupancyMap, pose: FloatArray | None, *, frame: str, aligned: bool
) -> FloatArray:
    """The ``"truth"`` panel of :func:`map_figure`: the ground truth moved by ``pose`` and
    titled with ``frame``, the one it is drawn in. Returns the box of its known cells."""
    ax.set_label("truth")
    truth_box = _draw_map(ax, truth, pose)
    ax.set_title(
        f"ground truth {truth.topic}" + (f" (in {frame})" if aligned else f" ({frame})"),
        fontsize=9,
    )
    ax.set_xlabel(f"x [m] ({frame})")
    return truth_box


def _outline_obstacles(ax: Axes, truth: OccupancyMap, pose: FloatArray | None) -> None:
    """Outline the ground truth's occupied cells in red on ``ax``, the truth moved by ``pose``."""
    centres = (np.arange(truth.width) + 0.5) * truth.resolution
    rows = (np.arange(truth.height) + 0.5) * truth.resolution
    ax.contour(
        centres,
        rows,
        (truth.data == 100).astype(float),
        levels=[0.5],
        colors="#d62728",
        linewidths=0.7,
        transform=_placement(truth, pose) + ax.transData,
    )
