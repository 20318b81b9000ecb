"""Worlds: the world file, random worlds, free poses and the exact ground-truth raster."""

from __future__ import annotations

import math
import re
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath

from sonarcal.errors import ConfigError, InputError
from sonarcal.sim import WorldConfig, load_world, random_world, rasterise, sample_free_pose
from sonarcal.sim.geometry import point_segment_distance
from sonarcal.sim.world import ROOM, sample_free_poses

ROOM3 = "[room]\nvertices = [[0,0],[4,0],[4,4]]\n"
EXAMPLE = Path(str(resources.files("sonarcal") / "data" / "example_world.toml"))


def test_example_world_file_loads() -> None:
    world = load_world(EXAMPLE)
    assert world.segments.shape == (22, 4)
    np.testing.assert_array_equal(world.bounds, [0.0, 0.0, 8.0, 6.0])
    assert (world.polygon == ROOM).sum() == 4
    assert (world.polygon == -1).sum() == 1  # the glass partition is an open wall
    assert world.n_polygons == 5  # room + 4 closed obstacles
    partition = world.polygon == -1
    np.testing.assert_array_equal(world.segments[partition], [[3.0, 1.0, 4.5, 2.5]])
    assert world.reflection[partition][0] == 1.0
    assert world.specular[partition][0]
    armchair = world.polygon == 3
    assert not world.specular[armchair].any()
    assert (world.reflection[armchair] == 0.4).all()
    assert world.inside_obstacle(np.array([[1.5, 4.5], [4.0, 4.0]])).tolist() == [True, False]
    assert world.inside_room(np.array([[4.0, 3.0], [9.0, 3.0]])).tolist() == [True, False]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[room]\nvertices = [[0,0],[1,0],[1,1]]\ncolour = 1", "unknown key room.colour"),
        ("[room]\nvertices = [[0,0],[1,0]]", "room.vertices must be at least 3"),
        ("[room]\nvertices = [[0,0],[1,0],[1,1]]\nreflection = 1.5", "room.reflection must be in"),
        ("[room]\nvertices = [[0,0],[2,0],[2,0],[0,2]]", "zero-length edge"),
        ("[room]\nvertices = [[0,0],[1,1],[2,2]]", "encloses no area"),
        (
            ROOM3 + "[[obstacle]]\nvertices = [[1,1]]\nclosed = false",
            "obstacle[0].vertices must be at least 2",
        ),
        (
            ROOM3 + "[[obstacle]]\nvertices=[[1,1],[2,2]]\nclosed=false\nspecular=1",
            "obstacle[0].specular must be true or false",
        ),
        ("[[obstacle]]\nvertices = [[1,1],[2,2]]", "needs a [room]"),
        ("format_version = 7\n[room]\nvertices = [[0,0],[1,0],[1,1]]", "format_version 7"),
        ("[room\n", "not valid TOML"),
    ],
)
def test_bad_world_files_name_the_problem(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "w.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_world(path)


def test_missing_world_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"world file .* cannot be read"):
        load_world(tmp_path / "nope.toml")


def test_random_worlds_obey_their_configuration() -> None:
    cfg = WorldConfig()
    rng = np.random.default_rng(3)
    for _ in range(30):
        world = random_world(cfg, rng=rng)
        x0, y0, x1, y1 = world.bounds
        assert (x0, y0) == (0.0, 0.0)
        assert cfg.room_size_min <= x1 <= cfg.room_size_max
        assert cfg.room_size_min <= y1 <= cfg.room_size_max
        inner = world.polygon != ROOM
        xs, ys = world.segments[inner][:, [0, 2]], world.segments[inner][:, [1, 3]]
        assert (xs > 0).all()
        assert (xs < x1).all()
        assert (ys > 0).all()
        assert (ys < y1).all()
        assert (world.reflection >= cfg.reflection_min).all()
        assert (world.reflection <= cfg.reflection_max).all()
        obstacles = len(set(world.polygon[world.polygon > 0].tolist()))
        walls = int((world.polygon == -1).sum())
        assert cfg.obstacles_min <= obstacles + walls <= cfg.obstacles_max
    a = random_world(cfg, rng=np.random.default_rng(9))
    b = random_world(cfg, rng=np.random.default_rng(9))
    np.testing.assert_array_equal(a.segments, b.segments)


def test_free_poses_fit_the_robot() -> None:
    world = load_world(EXAMPLE)
    poses = sample_free_poses(world, 0.25, 500, rng=np.random.default_rng(1), clearance=0.05)
    assert poses.shape == (500, 3)
    assert (point_segment_distance(poses[:, :2], world.segments).min(axis=1) >= 0.3).all()
    assert world.inside_room(poses[:, :2]).all()
    assert not world.inside_obstacle(poses[:, :2]).any()
    assert (np.abs(poses[:, 2]) <= math.pi).all()
    # uniform over the free space: both halves of the room get their share
    left = (poses[:, 0] < 4.0).mean()
    assert 0.35 < left < 0.65
    one = sample_free_pose(world, 0.25, rng=np.random.default_rng(1))
    assert one.shape == (3,)


def test_no_free_pose_is_an_error() -> None:
    with pytest.raises(InputError, match="no free place"):
        sample_free_pose(load_world(EXAMPLE), 5.0, rng=np.random.default_rng(0))


def _touched(seg: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(k,) does the closed segment meet each closed box [lo, hi] (k, 2)? Liang–Barsky."""
    p0, d = seg[:2], seg[2:] - seg[:2]
    t0, t1 = np.zeros(len(lo)), np.ones(len(lo))
    ok = np.ones(len(lo), dtype=bool)
    for k in range(2):
        for p, q in ((-d[k], p0[k] - lo[:, k]), (d[k], hi[:, k] - p0[k])):
            if p == 0:
                ok &= q >= 0
            elif p < 0:
                t0 = np.maximum(t0, q / p)
            else:
                t1 = np.minimum(t1, q / p)
    return np.asarray(ok & (t0 <= t1))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31))
def test_rasterise_matches_a_per_cell_reference(seed: int) -> None:
    world = random_world(WorldConfig(), rng=np.random.default_rng(seed))
    res = 0.1
    data, origin = rasterise(world, res)
    rows, cols = data.shape
    rr, cc = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    lo = origin + np.stack([cc.ravel(), rr.ravel()], axis=1) * res
    centre = lo + res / 2
    tol = 1e-7
    wide = np.any([_touched(s, lo - tol, lo + res + tol) for s in world.segments], axis=0)
    narrow = np.any([_touched(s, lo + tol, lo + res - tol) for s in world.segments], axis=0)
    room = MplPath(world.segments[world.polygon == ROOM][:, :2]).contains_points(centre)
    solid = np.zeros(len(lo), dtype=bool)
    for k in range(1, world.n_polygons):
        solid |= MplPath(world.segments[world.polygon == k][:, :2]).contains_points(centre)
    want = np.where(narrow | solid, 100, np.where(room, 0, -1))
    clear = wide == narrow  # cells a segment only grazes within tol are left out
    np.testing.assert_array_equal(data.reshape(-1)[clear], want[clear])
    assert clear.mean() > 0.99


def test_rasterise_example_world_layout() -> None:
    world = load_world(EXAMPLE)
    data, origin = rasterise(world, 0.25)
    np.testing.assert_allclose(origin, [-0.375, -0.375])
    assert data.shape == (27, 35)  # one cell to spare beyond the walls on every side
    # walls on round coordinates run through cell centres: exactly one cell thick
    assert (data[1, 1:34] == 100).all()
    assert (data[2, 5:30] == 0).all()
    assert (data[0] == -1).all()
    assert (data[-1] == -1).all()
    assert (data[:, 0] == -1).all()
    # the desk [1, 2.5] × [4, 5] is solid; the glass partition is a thin diagonal
    assert (data[17:22, 5:12] == 100).all()
    r, c = int((1.75 + 0.375) / 0.25), int((3.75 + 0.375) / 0.25)
    assert data[r, c] == 100
    assert data[r + 2, c - 2] == 0
    assert set(np.unique(data).tolist()) == {-1, 0, 100}


def test_a_room_drawn_in_millimetres_is_refused_before_its_map_is_made(tmp_path: Path) -> None:
    """An 8 km room at 0.05 m asked numpy for 143 GiB (a MemoryError traceback)."""
    path = tmp_path / "mm.toml"
    path.write_text("[room]\nvertices = [[0, 0], [8000, 0], [8000, 6000], [0, 6000]]\n")
    with pytest.raises(ConfigError, match=r"8000 × 6000 m: .* 160,003 × 120,003 cells at 0\.05 m"):
        rasterise(load_world(path), 0.05)
    assert rasterise(load_world(path), 2.0)[0].shape == (3003, 4003)  # coarse enough: made
