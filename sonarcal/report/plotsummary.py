"""What ``sonarcal plot`` drew: one :class:`PlotSummary`, with what the figure of each kind shows.

Returned by :func:`sonarcal.report.drawing.draw`; the CLI prints its one line from the attributes
and ``plot --json`` prints :meth:`PlotSummary.to_json`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

Kind = Literal["model", "reliability", "curve", "world", "map"]


@dataclass(frozen=True)
class ModelShown:
    """The model figure (figure 4): its columns' readings ``ranges`` m (+inf: no echo) and its
    rows (``network``, then the baselines compared)."""

    ranges: tuple[float, ...]
    rows: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {"ranges": list(self.ranges), "rows": list(self.rows)}


@dataclass(frozen=True)
class ReliabilityShown:
    """The reliability diagram: the samples scored on and each model's Brier score per range bin
    (None: no labels in the bin); ``notes``: which of them were scored, when not all."""

    samples: str
    brier: dict[str, list[float | None]]
    notes: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class CurveShown:
    """The training curve: how many steps the model recorded."""

    steps: int

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class WorldShown:
    """A simulated log's world ``world`` (from 0): its readings and collisions; ``damage``: the
    log's damage notes, ``data_lost``: whether it lost data (the figure shows what was read)."""

    log: str
    world: int
    readings: int
    collisions: int
    damage: tuple[str, ...] = ()
    data_lost: bool = False

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class MapShown:
    """A grids file's fused map: how many maps its topic holds, the last one's ``fused`` stats
    (:meth:`sonarcal.report.views.OccupancyMap.stats`), whether a ground truth was drawn beside
    it and whether it was aligned with the fused map; ``damage``, ``data_lost``: as for a world."""

    grids: str
    maps: int
    fused: dict[str, Any]
    ground_truth: bool
    aligned: bool
    damage: tuple[str, ...] = ()
    data_lost: bool = False

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


Shown = ModelShown | ReliabilityShown | CurveShown | WorldShown | MapShown


@dataclass(frozen=True)
class PlotSummary:
    """The figure written to ``output``: its kind, what it shows, its size in pixels and dpi."""

    output: str
    kind: Kind
    shown: Shown
    width_px: int
    height_px: int
    dpi: float

    @property
    def warnings(self) -> list[str]:
        """The input's damage notes, after a line saying the figure lacks what it lost (if any)."""
        if isinstance(self.shown, ReliabilityShown):
            return list(self.shown.notes)
        if not isinstance(self.shown, WorldShown | MapShown):
            return []
        head = "damaged input: the figure shows what was still read"
        return [head] * self.shown.data_lost + list(self.shown.damage)

    def to_json(self) -> dict[str, Any]:
        return {
            "output": self.output,
            "kind": self.kind,
            **self.shown.to_json(),
            "width_px": self.width_px,
            "height_px": self.height_px,
            "dpi": self.dpi,
        }
