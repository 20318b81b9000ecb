"""`sonarcal plot`: the figures' sizes, and that their pixels show what they should.

Pixel colours are turned back into probabilities by inverting the colour map, so a test can say
"the cell ahead at the reading's range is hot and the cells just in front are below the prior".
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from sonarcal import load_model
from sonarcal.cli._app import _jsonable
from sonarcal.core.samples import save_samples
from sonarcal.errors import InputError
from sonarcal.logs.simlog import write_simulation_log
from sonarcal.models.modelfile import save_model
from sonarcal.models.synthetic import ConeArcModel, synthetic_samples
from sonarcal.models.training import train_model
from sonarcal.report.drawing import PlotRequest, build_figure, draw, panel_ranges, parse_ranges
from sonarcal.report.figures import (
    MAP_CMAP,
    PROBABILITY_CMAP,
    UNKNOWN_COLOUR,
    FigureSize,
    map_figure,
    model_figure,
    save_figure,
    world_figure,
)
from sonarcal.report.plotsummary import PlotSummary, ReliabilityShown
from sonarcal.report.views import OccupancyMap, read_world
from sonarcal.sim.config import default_config, with_overrides
from tests.conftest import run_sonarcal


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A model trained on samples from a known cone-and-arc P(occ | s), its test samples, a log."""
    folder = tmp_path_factory.mktemp("plot")
    train = synthetic_samples(20000, rng=np.random.default_rng(0))
    test = synthetic_samples(2000, rng=np.random.default_rng(1))
    paths = {"model": folder / "model.npz", "samples": folder / "test.npz"}
    save_model(paths["model"], train_model(train, seed=0), force=False)
    save_samples(paths["samples"], test, meta={}, force=False)
    paths["log"] = folder / "sim.mcap"
    cfg = with_overrides(default_config(), **{"world.world_every": 40})
    write_simulation_log(paths["log"], cfg, episodes=120, seed=3)
    return paths


def _pixels(fig: Figure, path: Path) -> np.ndarray:
    """Save ``fig`` as PNG and read it back as (rows, cols, 3) floats in [0, 1], top row first."""
    save_figure(fig, path, force=True)
    return imread(path)[..., :3]


def _at(fig: Figure, image: np.ndarray, label: str, xy: tuple[float, float]) -> np.ndarray:
    """The RGB of the pixel showing data point ``xy`` in the Axes labelled ``label``."""
    ax = next(a for a in fig.axes if a.get_label() == label)
    x, y = ax.transData.transform(xy)
    return image[image.shape[0] - 1 - round(y), round(x)]


def _probability(rgb: np.ndarray) -> float:
    """Invert the probability colour map: the p whose colour is nearest to ``rgb``."""
    table = mpl.colormaps[PROBABILITY_CMAP](np.linspace(0, 1, 256))[:, :3]
    return float(np.argmin(((table - rgb) ** 2).sum(axis=1)) / 255)


def test_figure_4_is_hot_at_the_echo_and_below_the_prior_in_front(
    files: dict[str, Path], tmp_path: Path
) -> None:
    model = load_model(files["model"])
    fig = model_figure(
        model, ranges=[1.0, 1.5, np.inf], compare=["gaussian"], size=FigureSize(dpi=80)
    )
    image = _pixels(fig, tmp_path / "fig4.png")
    assert image.shape[:2] == (round(fig.get_figheight() * 80), round(fig.get_figwidth() * 80))
    grid = model.grid
    for s in (1.0, 1.5):
        label = f"network s={s:.2f}"
        predicted = model.predict(np.array([s]))[0]
        # points inside a cell, away from its edges (an older matplotlib blends across them)
        points = {"hot": (s + 0.06, 0.06), "free": (s - 0.6, 0.06), "behind": (-s - 0.125, 0.06)}
        seen = {}
        for name, xy in points.items():
            row, col, _ = grid.cell_index(np.array(xy))
            seen[name] = _probability(_at(fig, image, label, xy))
            # the panel shows the model's value of that very cell, the right way round
            assert abs(seen[name] - predicted[row, col]) < 0.02, (s, name)
        # hot at the echo, below the prior 0.5 in front, the background behind
        assert seen["hot"] > seen["free"] + 0.2, (s, seen)
        assert seen["free"] < 0.3, (s, seen)  # well below the prior 0.5
        assert abs(seen["behind"] - ConeArcModel().p_background) < 0.1, (s, seen)
    no_echo = _probability(_at(fig, image, "network s=inf", (1.0, 0.06)))
    assert no_echo < 0.2
    # the gaussian row exists, one panel per range, and the colour bar is shared
    assert sorted(a.get_label() for a in fig.axes if a.get_label().startswith("gaussian")) == [
        "gaussian s=1.00",
        "gaussian s=1.50",
        "gaussian s=inf",
    ]


def test_the_same_figure_gives_the_same_bytes(files: dict[str, Path], tmp_path: Path) -> None:
    model = load_model(files["model"])
    for suffix in ("png", "svg", "pdf"):
        outputs = []
        for k in range(2):
            fig = model_figure(model, ranges=[0.5, 1.0])
            save_figure(fig, tmp_path / f"{k}.{suffix}", force=True)
            outputs.append((tmp_path / f"{k}.{suffix}").read_bytes())
        assert outputs[0] == outputs[1], suffix
    with pytest.raises(InputError, match=r"\.png, \.svg or \.pdf"):
        save_figure(fig, tmp_path / "fig.jpg", force=True)


def test_panel_ranges_default_within_the_limits_and_refuse_outside(
    files: dict[str, Path],
) -> None:
    model = load_model(files["model"])  # synthetic sensor: 0.2–3.0 m
    assert panel_ranges(model, PlotRequest()) == (0.5, 1.0, 1.5, 2.0, 2.5, np.inf)
    assert panel_ranges(model, PlotRequest(ranges=(1.0,), no_echo=False)) == (1.0,)
    with pytest.raises(InputError, match="outside the model's sensor limits"):
        panel_ranges(model, PlotRequest(ranges=(3.5,)))
    assert parse_ranges("0.5, 1,inf") == (0.5, 1.0, np.inf)
    with pytest.raises(InputError, match="not a number"):
        parse_ranges("0.5,far")
    with pytest.raises(InputError, match="that --hide-no-echo leaves out"):
        panel_ranges(model, PlotRequest(ranges=(1.0, np.inf), no_echo=False))
    twelve = tuple(np.linspace(0.5, 2.5, 11).tolist())
    assert len(panel_ranges(model, PlotRequest(ranges=twelve))) == 12
    with pytest.raises(InputError, match=r"13 panels .* give at most 12"):
        panel_ranges(model, PlotRequest(ranges=(*twelve, 2.9)))


def _grid(data: np.ndarray, frame: str, origin: tuple[float, float, float]) -> OccupancyMap:
    return OccupancyMap(data.astype(np.int8), 0.1, np.array(origin), frame, 0, f"/{frame}")


def test_map_figure_aligns_the_truth_and_colours_occupied_free_unknown(tmp_path: Path) -> None:
    truth = np.zeros((40, 60))
    truth[:, :10] = 100  # a wall along the left, x in [0, 1) m of the map frame
    fused = np.full((40, 60), -1)
    fused[:, 30:] = 5  # the right half seen free
    fused[:, 30:33] = 90  # and a wall seen there
    odom_t_map = np.array([2.0, -1.0, 0.0])  # map's origin sits at (2, -1) in odom
    fig = map_figure(
        _grid(fused, "odom", (0, 0, 0)), _grid(truth, "map", (0, 0, 0)), truth_pose=odom_t_map
    )
    image = _pixels(fig, tmp_path / "map.png")
    grey = mpl.colormaps[MAP_CMAP]
    # truth panel, in odom: the wall is at x in [2, 3), free space right of it
    assert np.allclose(_at(fig, image, "truth", (2.5, 1.0)), grey(1.0)[:3], atol=0.05)
    assert np.allclose(_at(fig, image, "truth", (4.5, 1.0)), grey(0.0)[:3], atol=0.05)
    # fused panel: unknown pale blue, occupied dark, free light
    unknown = mpl.colors.to_rgb(UNKNOWN_COLOUR)
    assert np.allclose(_at(fig, image, "fused", (2.5, 2.0)), unknown, atol=0.05)
    assert np.allclose(_at(fig, image, "fused", (3.15, 2.0)), grey(0.9)[:3], atol=0.05)
    assert np.allclose(_at(fig, image, "fused", (5.0, 2.0)), grey(0.05)[:3], atol=0.05)
    # the two panels share their limits in the fused map's frame
    fused_ax, truth_ax = fig.axes[0], fig.axes[1]
    assert fused_ax.get_xlim() == truth_ax.get_xlim()


@pytest.mark.parametrize(
    ("ring", "fmt", "transducers"),
    [("pioneer3dx-front", "mcap", 8), ("pioneer3dx", "ros1-pointcloud", 16)],
)
def test_a_ring_log_world_counts_every_transducer_and_its_bumps(
    tmp_path: Path, ring: str, fmt: str, transducers: int
) -> None:
    """A ring's readings (eight /sonar/<i> topics, or a RosAria point cloud) and a RosAria bag's
    /bumper contacts were not counted: "0 readings", no collisions drawn."""
    log = tmp_path / ("ring.bag" if fmt.startswith("ros1") else "ring.mcap")
    made = run_sonarcal("simulate", "-o", log, "--episodes", 6, "--ring", ring, "--format", fmt)
    assert made.returncode == 0, made.stderr
    view = read_world(log)
    assert view.readings == transducers * 6  # a ring's first sweep starts before the map comes
    assert len(view.collisions) > 0


def test_flags_a_figure_does_not_read_are_said_to_be_ignored(
    files: dict[str, Path], tmp_path: Path
) -> None:
    result = run_sonarcal(
        "plot", files["model"], "--kind", "curve", "--compare", "gaussian", "--ranges", "1",
        "-o", tmp_path / "c.png",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "warning: the curve figure does not use --ranges, --compare: ignored" in result.stderr
    quiet = run_sonarcal("plot", files["model"], "--compare", "gaussian", "-o", tmp_path / "m.png")
    assert quiet.returncode == 0, quiet.stderr
    assert "ignored" not in quiet.stderr


def test_world_figure_shows_the_room_the_paths_and_every_collision(
    files: dict[str, Path], tmp_path: Path
) -> None:
    view = read_world(files["log"], index=1)
    assert (view.index, view.worlds, view.readings) == (1, 3, 40)
    xs = np.concatenate([p[:, 0] for p in view.paths])
    ys = np.concatenate([p[:, 1] for p in view.paths])
    width, height = view.truth.size_m
    ox, oy = view.truth.origin[:2]
    assert (xs > ox).all()
    assert (xs < ox + width).all()
    assert (ys > oy).all()
    assert (ys < oy + height).all()
    # each collision lies on a wall or obstacle of the ground-truth map
    col = ((view.collisions[:, 0] - ox) / view.truth.resolution).astype(int)
    row = ((view.collisions[:, 1] - oy) / view.truth.resolution).astype(int)
    near = np.zeros(len(col), dtype=bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            near |= view.truth.data[row + dr, col + dc] == 100
    assert len(view.collisions) > 10
    assert near.all()
    fig = world_figure(view, size=FigureSize(8, 6, 50))
    image = _pixels(fig, tmp_path / "world.png")
    assert image.shape[:2] == (300, 400)
    ax = fig.axes[0]
    col, row = (round(v) for v in ax.transData.transform((0.0, height / 2)))
    row = image.shape[0] - 1 - row
    wall = image[row - 2 : row + 3, col - 2 : col + 3].max(axis=-1)
    assert wall.min() < 0.2  # the room's wall x = 0, a cell or two wide here: black
    assert _at(fig, image, "world", (ox, height / 2)).min() > 0.6  # outside: unknown, pale


def _ok(result: Any) -> dict[str, Any]:
    assert result.exit_code == 0, (result.stdout, result.stderr)
    return dict(json.loads(result.stdout))


def _error(result: Any) -> str:
    """The one ``error:`` line of a failed command (exit code 1, no traceback)."""
    assert result.exit_code == 1, (result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    return str(lines[0])


def test_plot_cli_draws_figure_4_at_the_size_asked(files: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "fig4.png"
    result = run_sonarcal(
        "plot", files["model"], "-o", out, "--compare", "gaussian", "--dpi", "50", "--width", "12"
    )
    assert result.returncode == 0, result.stderr
    assert f"wrote {out}" in result.stdout
    assert "figure 4" in result.stdout
    assert imread(out).shape[:2] == (round((2.15 * 2 + 0.5) * 50), 600)


def test_plot_cli_every_kind_one_flag_away(
    files: dict[str, Path], tmp_path: Path, invoke: Callable[..., Any]
) -> None:
    cases = {
        "model": [files["model"], "--compare", "gaussian,histogram", "--ranges", "1,2"],
        "reliability": [files["model"], "--samples", files["samples"]],
        "curve": [files["model"], "--kind", "curve"],
        "world": ["--log", files["log"], "--world", "2"],
    }
    for kind, args in cases.items():
        out = tmp_path / f"{kind}.png"
        size = ["--dpi", "40", "--width", "10", "--height", "5", "--json"]
        summary = _ok(invoke("plot", *args, "-o", out, *size))
        assert summary["kind"] == kind
        assert imread(out).shape[:2] == (200, 400) == (summary["height_px"], summary["width_px"])
        if kind == "model":
            assert summary["ranges"] == [1.0, 2.0, None]  # None: +inf in JSON
            assert summary["rows"] == ["network", "gaussian", "histogram"]
        if kind == "reliability":
            network = [v for v in summary["brier"]["network"] if v is not None]
            assert 0 < np.mean(network) < 0.25  # on average below the prior's Brier


def test_plot_cli_refuses_what_it_cannot_draw(
    files: dict[str, Path], tmp_path: Path, invoke: Callable[..., Any]
) -> None:
    out = tmp_path / "f.png"
    assert "needs a MODEL.npz" in _error(invoke("plot", "-o", out))
    assert "--samples" in _error(invoke("plot", files["model"], "--kind", "reliability", "-o", out))
    unknown = invoke("plot", files["model"], "--compare", "elfes", "-o", out)
    assert unknown.exit_code == 2  # a usage error, as convert --compare's
    assert "Invalid value for --compare: unknown 'elfes': choose from gaussian, histogram, " in (
        unknown.stderr
    )
    message = _error(invoke("plot", "--log", files["log"], "--world", "9", "-o", out))
    assert "world 9 does not exist" in message
    assert "--grids" in _error(invoke("plot", "--kind", "map", "--log", files["log"], "-o", out))
    assert "not a sonarcal model" in _error(invoke("plot", files["samples"], "-o", out))
    assert not out.exists()
    out.write_bytes(b"keep")
    assert "--force" in _error(invoke("plot", files["model"], "-o", out))
    assert out.read_bytes() == b"keep"


def test_every_model_of_the_reliability_figure_has_a_colour_of_its_own(
    files: dict[str, Path],
) -> None:
    """base_rate was drawn in the Gaussian's blue (matplotlib's first colour)."""
    fig, _, _ = build_figure(PlotRequest(model=files["model"], samples=files["samples"]))
    curves = [
        line for line in fig.axes[0].get_lines() if line.get_label() != "perfectly calibrated"
    ]
    assert {line.get_label() for line in curves} >= {"network", "gaussian", "base_rate"}
    colours = [line.get_color() for line in curves]
    assert len(set(colours)) == len(colours)


def test_plot_json_is_the_summary_draw_returns(
    files: dict[str, Path], tmp_path: Path, invoke: Callable[..., Any]
) -> None:
    """`--json` prints the PlotSummary `draw` returns, nothing composed in the CLI."""
    out = tmp_path / "reliability.png"
    args = ("plot", files["model"], "--samples", files["samples"], "-o", out, "--json")
    printed = _ok(invoke(*args))
    request = PlotRequest(model=files["model"], samples=files["samples"])
    summary = draw(request, out, force=True)
    assert isinstance(summary, PlotSummary)
    assert printed == json.loads(json.dumps(_jsonable(summary.to_json())))
    assert summary.kind == printed["kind"] == "reliability"
    assert isinstance(summary.shown, ReliabilityShown)
