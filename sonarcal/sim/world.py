"""The 2-D world: a room's walls and obstacles as line segments with acoustic properties.

A world is a closed room outline (free inside) plus obstacles: closed polygons (occupied inside)
and open polylines (free-standing walls). Each edge has a reflection coefficient in [0, 1] and is
either specular (smooth: echoes only near normal incidence) or rough (diffuse). Worlds come from
:func:`random_world` or from a world file's parsed contents (:func:`world_from_dict`; the file
itself is read by :func:`sonarcal.sim.files.load_world`, format in docs/simulator.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError, InputError
from . import geometry
from .config import WorldConfig

FloatArray = NDArray[np.float64]

WORLD_FORMAT_VERSION = 1
ROOM = 0
"""``World.polygon`` value of the room's outline; open walls are -1, closed obstacles 1, 2, …"""


@dataclass(frozen=True)
class Surface:
    """One outline: ``vertices`` (k, 2) m, closed polygon or open polyline, per-edge acoustics."""

    vertices: FloatArray
    closed: bool
    reflection: FloatArray  # (edges,) in [0, 1]
    specular: NDArray[np.bool_]  # (edges,)

    @property
    def edges(self) -> FloatArray:
        """(edges, 4) x0, y0, x1, y1."""
        v = self.vertices
        ends = np.roll(v, -1, axis=0) if self.closed else v[1:]
        starts = v if self.closed else v[:-1]
        return np.concatenate([starts, ends], axis=1)


@dataclass(frozen=True, eq=False)
class World:
    """Line segments in the ``map`` frame with their acoustic properties.

    Attributes:
        segments: (m, 4) x0, y0, x1, y1, metres.
        reflection: (m,) amplitude reflection coefficient in [0, 1].
        specular: (m,) True for smooth surfaces, False for rough (diffuse) ones.
        polygon: (m,) -1 open wall, 0 room outline (free inside), k ≥ 1 closed obstacle k.
        bounds: (4,) xmin, ymin, xmax, ymax of the room outline, metres.
    """

    segments: FloatArray
    reflection: FloatArray
    specular: NDArray[np.bool_]
    polygon: NDArray[np.int64]
    bounds: FloatArray
    n_polygons: int = field(init=False)
    table: geometry.SegmentTable = field(init=False, repr=False)

    def __post_init__(self) -> None:
        m = self.segments.shape[0]
        if self.segments.shape != (m, 4) or self.reflection.shape != (m,):
            raise InputError(f"world arrays disagree: segments {self.segments.shape}")
        if self.specular.shape != (m,) or self.polygon.shape != (m,):
            raise InputError("world arrays disagree: specular/polygon must be (m,)")
        if np.count_nonzero(self.polygon == ROOM) < 3:
            raise InputError("a world needs a room outline of at least 3 edges")
        kinds = {"segments": np.float64, "reflection": np.float64, "specular": np.bool_}
        kinds |= {"polygon": np.int64, "bounds": np.float64}
        for name, kind in kinds.items():  # private read-only copies
            value: NDArray[Any] = np.array(getattr(self, name), dtype=kind)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if not np.isfinite(self.segments).all():
            raise InputError("world segments must be finite numbers")
        if ((self.reflection < 0) | (self.reflection > 1) | np.isnan(self.reflection)).any():
            raise InputError("world reflection coefficients must lie in [0, 1]")
        object.__setattr__(self, "n_polygons", int(self.polygon.max()) + 1)
        object.__setattr__(self, "table", geometry.SegmentTable.from_segments(self.segments))

    @classmethod
    def from_surfaces(cls, room: Surface, obstacles: Sequence[Surface]) -> World:
        """Assemble a world from the room outline (closed) and obstacle outlines."""
        if not room.closed:
            raise InputError("the room outline must be closed")
        parts = [room, *obstacles]
        ids: list[NDArray[np.int64]] = []
        next_id = 1
        for i, part in enumerate(parts):
            n = part.edges.shape[0]
            if i == 0:
                ids.append(np.full(n, ROOM, dtype=np.int64))
            elif part.closed:
                ids.append(np.full(n, next_id, dtype=np.int64))
                next_id += 1
            else:
                ids.append(np.full(n, -1, dtype=np.int64))
        v = room.vertices
        bounds = np.array([v[:, 0].min(), v[:, 1].min(), v[:, 0].max(), v[:, 1].max()])
        return cls(
            segments=np.concatenate([p.edges for p in parts]).astype(np.float64),
            reflection=np.concatenate([p.reflection for p in parts]).astype(np.float64),
            specular=np.concatenate([p.specular for p in parts]).astype(bool),
            polygon=np.concatenate(ids),
            bounds=bounds.astype(np.float64),
        )

    def inside_room(self, points: FloatArray) -> NDArray[np.bool_]:
        """(p,) True where points (p, 2) lie inside the room outline."""
        inside = geometry.inside_polygons(points, self.segments, self.polygon, self.n_polygons)
        return np.asarray(inside[:, ROOM])

    def inside_obstacle(self, points: FloatArray) -> NDArray[np.bool_]:
        """(p,) True where points (p, 2) lie inside any closed obstacle."""
        inside = geometry.inside_polygons(points, self.segments, self.polygon, self.n_polygons)
        return np.asarray(inside[:, 1:].any(axis=1))


def _surface(
    vertices: FloatArray, closed: bool, reflection: float, specular: bool, edges: int | None = None
) -> Surface:
    n = edges if edges is not None else (len(vertices) if closed else len(vertices) - 1)
    return Surface(
        np.asarray(vertices, dtype=np.float64),
        closed,
        np.full(n, reflection, dtype=np.float64),
        np.full(n, specular, dtype=bool),
    )


def random_world(cfg: WorldConfig, *, rng: np.random.Generator) -> World:
    """A rectangular room of random size with random boxes, rotated boxes, polygons and walls.

    The room spans ``[0, w] × [0, h]`` (w, h uniform in ``[room_size_min, room_size_max]``); each
    wall and each obstacle draws its reflection coefficient uniformly in
    ``[reflection_min, reflection_max]`` and is specular with ``specular_probability``. Obstacles
    lie wholly inside the room and may overlap one another.
    """
    w, h = rng.uniform(cfg.room_size_min, cfg.room_size_max, size=2)
    corners = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    room = Surface(
        corners,
        True,
        rng.uniform(cfg.reflection_min, cfg.reflection_max, size=4),
        rng.random(4) < cfg.specular_probability,
    )
    obstacles: list[Surface] = []
    for _ in range(int(rng.integers(cfg.obstacles_min, cfg.obstacles_max + 1))):
        kind = int(rng.integers(4))
        angle = rng.uniform(-math.pi, math.pi)
        if kind in (0, 1):  # box, rotated box
            sx, sy = rng.uniform(cfg.obstacle_size_min, cfg.obstacle_size_max, size=2)
            local = np.array([[-sx, -sy], [sx, -sy], [sx, sy], [-sx, sy]]) / 2.0
            if kind == 0:
                angle = 0.0
            closed = True
        elif kind == 2:  # convex polygon of 3-6 vertices
            k = int(rng.integers(3, 7))
            phi = np.sort(rng.uniform(0.0, 2.0 * math.pi, size=k))
            size = rng.uniform(cfg.obstacle_size_min, cfg.obstacle_size_max)
            radii = size / 2.0 * rng.uniform(0.6, 1.0, size=k)
            local = np.stack([radii * np.cos(phi), radii * np.sin(phi)], axis=1)
            local = _convex_hull(local)
            closed = True
        else:  # free-standing oblique wall
            length = rng.uniform(cfg.wall_length_min, cfg.wall_length_max)
            local = np.array([[-length / 2.0, 0.0], [length / 2.0, 0.0]])
            closed = False
        c, s = math.cos(angle), math.sin(angle)
        rotated = local @ np.array([[c, s], [-s, c]])
        reach = np.abs(rotated).max(axis=0) + 0.05
        centre = rng.uniform(reach, [w, h] - reach)
        reflection = float(rng.uniform(cfg.reflection_min, cfg.reflection_max))
        specular = bool(rng.random() < cfg.specular_probability)
        obstacles.append(_surface(rotated + centre, closed, reflection, specular))
    return World.from_surfaces(room, obstacles)


def _convex_hull(points: FloatArray) -> FloatArray:
    """Counter-clockwise convex hull (monotone chain) of (k, 2) points; keeps ≥ 3 of them."""
    pts = points[np.lexsort((points[:, 1], points[:, 0]))]

    def half(seq: FloatArray) -> list[FloatArray]:
        out: list[FloatArray] = []
        for p in seq:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) > 0:
                    break
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    hull = np.array(lower[:-1] + upper[:-1])
    return hull if len(hull) >= 3 else points


def sample_free_poses(
    world: World,
    radius: float,
    count: int,
    *,
    rng: np.random.Generator,
    clearance: float = 0.0,
    attempts: int = 1000,
) -> FloatArray:
    """``count`` independent random poses (x, y, yaw) where the robot's disc fits.

    Positions are uniform over the free space: inside the room, outside every closed obstacle, at
    least ``radius + clearance`` m from every segment; yaw is uniform in [-π, π). Candidates are
    drawn in batches whose size depends only on ``count`` (rejection sampling).

    Returns:
        (count, 3) poses in ``map``.

    Raises:
        InputError: fewer than ``count`` found in ``attempts`` batches (the world leaves no room).
    """
    lo, hi = world.bounds[:2], world.bounds[2:]
    need = radius + clearance
    batch = 32 * max(1, -(-count // 8))
    found: list[FloatArray] = []
    have = 0
    for _ in range(attempts):
        pts = rng.uniform(lo, hi, size=(batch, 2))
        yaw = rng.uniform(-math.pi, math.pi, size=(batch, 1))
        ok = geometry.point_segment_distance(pts, world.segments).min(axis=1) >= need
        if ok.any():
            inside = geometry.inside_polygons(
                pts[ok], world.segments, world.polygon, world.n_polygons
            )
            ok[ok] = inside[:, ROOM] & ~inside[:, 1:].any(axis=1)
        found.append(np.concatenate([pts[ok], yaw[ok]], axis=1))
        have += int(ok.sum())
        if have >= count:
            return np.concatenate(found)[:count]
    raise InputError(f"no free place for a robot of radius {radius} m in this world")


def sample_free_pose(
    world: World, radius: float, *, rng: np.random.Generator, clearance: float = 0.0
) -> FloatArray:
    """One random free pose (3,) x, y (m), yaw (rad); see :func:`sample_free_poses`."""
    return np.asarray(sample_free_poses(world, radius, 1, rng=rng, clearance=clearance)[0])


MAX_MAP_CELLS = 16_000_000  # a 200 m square room at 0.05 m: 16 MB a map message


def map_shape(world: World, resolution: float) -> tuple[tuple[int, int], FloatArray]:
    """``((rows, cols), origin_xy)`` of the world's ground-truth map (see :func:`rasterise`).

    Raises:
        ConfigError: the map would exceed :data:`MAX_MAP_CELLS` (a room drawn in millimetres,
            or a resolution too fine for its size).
    """
    lo, hi = world.bounds[:2], world.bounds[2:]
    origin = (np.floor(lo / resolution) - 1.5) * resolution
    cols, rows = (np.floor((hi - origin) / resolution) + 2).astype(np.int64)
    if int(rows) * int(cols) > MAX_MAP_CELLS:
        width, height = hi - lo
        raise ConfigError(
            f"the room is {width:g} × {height:g} m: its ground-truth map would be {int(cols):,} × "
            f"{int(rows):,} cells at {resolution:g} m, more than {MAX_MAP_CELLS:,} (vertices in "
            "millimetres? else a coarser world.map_resolution)"
        )
    return (int(rows), int(cols)), origin


def rasterise(world: World, resolution: float) -> tuple[NDArray[np.int8], FloatArray]:
    """The world as a ``nav_msgs/OccupancyGrid``: 100 occupied, 0 free, -1 outside the room.

    Occupied: every cell whose closed square touches a segment (the supercover of the edges) and
    every cell whose centre lies inside a closed obstacle; outside: cells whose centre is outside
    the room outline and touch no segment. The grid covers the room's bounds with at least one
    cell to spare on every side; its origin lies 1.5 cells below a multiple of ``resolution``, so
    walls on round coordinates run through cell centres and are one cell thick.

    Returns:
        ``(data, origin_xy)``: int8 (rows, cols) indexed ``[row=y, col=x]`` (row-major like
        ``OccupancyGrid.data``); (2,) x, y of the lower-left corner of cell [0, 0], m.
    """
    if not (math.isfinite(resolution) and resolution > 0):
        raise InputError(f"map resolution must be a positive number, got {resolution!r}")
    shape, origin = map_shape(world, resolution)
    interior = geometry.polygon_interior_cells(
        world.segments,
        polygon=world.polygon,
        n_polygons=world.n_polygons,
        origin=origin,
        resolution=resolution,
        shape=shape,
    )
    data = np.where(interior[ROOM], 0, -1).astype(np.int8)
    data[interior[1:].any(axis=0)] = 100
    r, c = geometry.supercover_cells(world.segments, origin, resolution, shape)
    data[r, c] = 100
    return data, origin


# --------------------------------------------------------------------------- world files


_ROOM_KEYS = {"vertices", "reflection", "specular"}
_OBSTACLE_KEYS = {"vertices", "closed", "reflection", "specular"}


def _vertices(where: str, value: Any, closed: bool) -> FloatArray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where}.vertices must be a list of [x, y] pairs") from err
    need = 3 if closed else 2
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < need:
        raise ConfigError(f"{where}.vertices must be at least {need} [x, y] pairs, got {value!r}")
    if not np.isfinite(v).all():
        raise ConfigError(f"{where}.vertices must be finite numbers")
    ends = np.roll(v, -1, axis=0) if closed else v[1:]
    starts = v if closed else v[:-1]
    if (np.hypot(*(ends - starts).T) <= 0).any():
        raise ConfigError(
            f"{where}.vertices has two equal consecutive vertices (a zero-length edge)"
        )
    if closed:
        area = 0.5 * np.sum(starts[:, 0] * ends[:, 1] - ends[:, 0] * starts[:, 1])
        if abs(area) <= 0:
            raise ConfigError(f"{where}.vertices encloses no area")
    return v


def _acoustics(where: str, table: Mapping[str, Any]) -> tuple[float, bool]:
    reflection = table.get("reflection", 1.0)
    specular = table.get("specular", True)
    if isinstance(reflection, bool) or not isinstance(reflection, int | float):
        raise ConfigError(f"{where}.reflection must be a number in [0, 1], got {reflection!r}")
    if not 0.0 <= float(reflection) <= 1.0:
        raise ConfigError(f"{where}.reflection must be in [0, 1], got {reflection!r}")
    if not isinstance(specular, bool):
        raise ConfigError(f"{where}.specular must be true or false, got {specular!r}")
    return float(reflection), specular


def _known(where: str, table: Any, keys: set[str]) -> Mapping[str, Any]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} must be a table, got {table!r}")
    for key in table:
        if key not in keys:
            raise ConfigError(f"unknown key {where}.{key}; valid keys: {', '.join(sorted(keys))}")
    return table


def world_from_dict(data: Mapping[str, Any]) -> World:
    """A world from the parsed contents of a world file (see :func:`load_world`)."""
    _known("world file", data, {"format_version", "room", "obstacle"})
    version = data.get("format_version", WORLD_FORMAT_VERSION)
    if version != WORLD_FORMAT_VERSION:
        raise ConfigError(
            f"world file format_version {version!r} is not supported (this sonarcal reads "
            f"{WORLD_FORMAT_VERSION})"
        )
    if "room" not in data:
        raise ConfigError("world file needs a [room] table with the room's outline")
    room_t = _known("room", data["room"], _ROOM_KEYS)
    if "vertices" not in room_t:
        raise ConfigError("room.vertices is missing")
    room_v = _vertices("room", room_t["vertices"], closed=True)
    room = _surface(room_v, True, *_acoustics("room", room_t))
    raw = data.get("obstacle", [])
    if not isinstance(raw, list):
        raise ConfigError("obstacle must be an array of tables ([[obstacle]])")
    obstacles = []
    for i, item in enumerate(raw):
        where = f"obstacle[{i}]"
        table = _known(where, item, _OBSTACLE_KEYS)
        closed = table.get("closed", True)
        if not isinstance(closed, bool):
            raise ConfigError(f"{where}.closed must be true or false, got {closed!r}")
        if "vertices" not in table:
            raise ConfigError(f"{where}.vertices is missing")
        v = _vertices(where, table["vertices"], closed)
        obstacles.append(_surface(v, closed, *_acoustics(where, table)))
    return World.from_surfaces(room, obstacles)


def require_world(config: WorldConfig, world: World | None) -> None:
    """Refuse to run without the world a configuration's ``world.file`` names (the pure core
    reads no files: the caller reads it, :func:`sonarcal.sim.files.configured_world`).

    Raises:
        InputError: ``config.file`` is set and ``world`` is None.
    """
    if world is None and config.file:
        raise InputError(
            f"the configuration names the world file {config.file}: read it with "
            "sonarcal.sim.files.configured_world(config) and pass it as world="
        )
