"""The samples file of SPEC §3: the ``(s, G_bin)`` pairs that extract makes and train reads.

Arrays: ``ranges`` float32 (n,) metres (``+inf`` no echo, ``-inf`` too close); ``labels`` int8
(n, cells, cells) with -1 unknown, 0 free, 1 hit, indexed ``[sample, row=y, col=x]`` in the sensor
grid; ``stamps`` float64 (n,) log time of each reading in seconds (for the time-ordered validation
split); optionally ``transducer`` int64 (n,), each sample's index into ``meta.transducers`` (the
table of the transducers that made them: frame, ring number, mount); ``meta`` JSON. Files written
before transducers were recorded have neither and load with ``transducer`` None (one sensor).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._version import __version__
from ..errors import InputError
from .grid import Grid
from .npzfile import read_npz, write_npz

FORMAT_VERSION = 1
UNKNOWN, FREE, HIT = -1, 0, 1
DEFAULT_FIELD_OF_VIEW = math.radians(30.0)
"""rad: a sensor's cone width when its field of view is unknown."""


@dataclass(frozen=True)
class SensorLimits:
    """What the Range messages said about the sensor (REP 117 limits), metres and radians.

    ``field_of_view`` NaN: unknown. Drivers that do not know the beam publish 0, so any value that
    is not finite and > 0 is stored as unknown.
    """

    min_range: float
    max_range: float
    field_of_view: float = float("nan")

    def __post_init__(self) -> None:
        if not (math.isfinite(self.field_of_view) and self.field_of_view > 0):
            object.__setattr__(self, "field_of_view", float("nan"))

    def cone_width(self) -> float:
        """rad: the recorded ``field_of_view``, else :data:`DEFAULT_FIELD_OF_VIEW`."""
        return DEFAULT_FIELD_OF_VIEW if math.isnan(self.field_of_view) else self.field_of_view

    def warnings(self) -> list[str]:
        """What extract, train and convert warn of these limits: an unknown field of view."""
        if not math.isnan(self.field_of_view):
            return []
        return [
            "beam width unknown: the sensor gives no field_of_view (0, negative or NaN), so it is "
            f"recorded as unknown; the cone models and convert's reading novelty use "
            f"{math.degrees(DEFAULT_FIELD_OF_VIEW):g}° instead, and no cell counts as in the beam"
        ]

    def to_json(self) -> dict[str, float | None]:
        fov = None if math.isnan(self.field_of_view) else self.field_of_view
        return {"min_range": self.min_range, "max_range": self.max_range, "field_of_view": fov}

    @classmethod
    def from_json(cls, data: Any) -> SensorLimits:
        try:
            fov = data.get("field_of_view")
            return cls(
                float(data["min_range"]),
                float(data["max_range"]),
                float("nan") if fov is None else float(fov),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise InputError(f"sensor limits malformed in meta: {data!r}") from err


@dataclass(frozen=True)
class Transducer:
    """One transducer that made samples: its ``frame``, its ring number (``sonar_3`` → 3, None
    for a frame without one) and ``mount`` (3,) x, y (m), heading (rad) in the body frame."""

    frame: str
    number: int | None
    mount: NDArray[np.float64]

    def to_json(self) -> dict[str, Any]:
        return {"frame": self.frame, "number": self.number, "mount": self.mount.tolist()}

    @classmethod
    def from_json(cls, data: Any) -> Transducer:
        try:
            number = data["number"]
            mount = np.asarray(data["mount"], dtype=np.float64)
            if mount.shape != (3,) or not (number is None or isinstance(number, int)):
                raise ValueError(data)
            return cls(str(data["frame"]), number, mount)
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"transducer malformed in meta: {data!r}") from err


@dataclass(frozen=True)
class Samples:
    """A set of labelled readings in time order (pooled over transducers).

    ``transducer`` (n,) int64 indexes ``transducers``; None when the samples do not say (files
    from before transducers were recorded: one sensor).
    """

    ranges: NDArray[np.float32]
    labels: NDArray[np.int8]
    stamps: NDArray[np.float64]
    grid: Grid
    sensor: SensorLimits
    meta: dict[str, Any] = field(default_factory=dict)
    transducer: NDArray[np.int64] | None = None
    transducers: tuple[Transducer, ...] = ()

    def __post_init__(self) -> None:
        n = self.ranges.shape[0]
        cells = self.grid.cells
        if (
            self.ranges.ndim != 1
            or self.labels.shape != (n, cells, cells)
            or self.stamps.shape != (n,)
        ):
            raise InputError(
                f"samples arrays disagree: ranges {self.ranges.shape}, labels {self.labels.shape}, "
                f"stamps {self.stamps.shape} for a {cells}×{cells} grid"
            )
        if self.transducer is not None and (
            self.transducer.shape != (n,)
            or (
                n
                and not 0 <= self.transducer.min() <= self.transducer.max() < len(self.transducers)
            )
        ):
            raise InputError(
                f"samples' transducer indices {self.transducer.shape} do not index the "
                f"{len(self.transducers)} transducers of the table"
            )
        if np.isnan(self.ranges).any():
            raise InputError("samples hold NaN ranges; NaN readings must be dropped by extract")

    def __len__(self) -> int:
        return int(self.ranges.shape[0])

    @property
    def n_labels(self) -> int:
        """Number of labelled (free or hit) cells over all samples."""
        return int(np.count_nonzero(self.labels != UNKNOWN))

    def per_transducer(self) -> list[Samples]:
        """The samples of each transducer of the table (in table order), each naming only its
        own transducer; [] for samples that do not say which made them."""
        if self.transducer is None:
            return []
        parts = []
        for index, transducer in enumerate(self.transducers):
            own = self.select(self.transducer == index)
            parts.append(
                replace(
                    own,
                    transducer=np.zeros(len(own), dtype=np.int64),
                    transducers=(transducer,),
                )
            )
        return parts

    def select(self, index: slice | NDArray[np.int64] | NDArray[np.bool_]) -> Samples:
        """A subset of the samples (same grid, sensor and meta)."""
        return Samples(
            self.ranges[index],
            self.labels[index],
            self.stamps[index],
            self.grid,
            self.sensor,
            self.meta,
            None if self.transducer is None else self.transducer[index],
            self.transducers,
        )


def save_samples(path: Path, samples: Samples, *, meta: dict[str, Any], force: bool) -> None:
    """Write ``samples`` to ``path`` atomically; ``meta`` adds sources, counts and options."""
    full_meta = {
        **meta,
        "kind": "samples",
        "format_version": FORMAT_VERSION,
        "sonarcal_version": __version__,
        "grid": samples.grid.to_json(),
        "sensor": samples.sensor.to_json(),
    }
    if samples.transducer is not None:
        full_meta["transducers"] = [t.to_json() for t in samples.transducers]
    arrays: dict[str, np.ndarray] = {
        "ranges": samples.ranges.astype(np.float32),
        "labels": samples.labels.astype(np.int8),
        "stamps": samples.stamps.astype(np.float64),
    }
    if samples.transducer is not None:
        arrays["transducer"] = samples.transducer.astype(np.int64)
    write_npz(path, arrays, full_meta, force=force)


def load_samples(path: Path) -> Samples:
    """Read and validate a samples file; anything malformed is an :class:`InputError`."""
    arrays, meta = read_npz(path, kind="samples", max_version=FORMAT_VERSION)
    for name, kind in (("ranges", "f"), ("labels", "i")):
        if name not in arrays or arrays[name].dtype.kind != kind:
            raise InputError(f"{path}: samples file lacks a valid '{name}' array")
    grid = Grid.from_json(meta.get("grid"))
    labels = arrays["labels"]
    if labels.size and (labels.min() < UNKNOWN or labels.max() > HIT):
        raise InputError(f"{path}: labels must be -1 (unknown), 0 (free) or 1 (hit)")
    ranges = arrays["ranges"].astype(np.float32)
    stamps = arrays.get("stamps", np.arange(ranges.shape[0], dtype=np.float64)).astype(np.float64)
    transducer = arrays.get("transducer")
    if transducer is not None and transducer.dtype.kind not in "iu":
        raise InputError(f"{path}: samples file's 'transducer' array is not integer")
    table = meta.get("transducers", []) if transducer is not None else []
    if not isinstance(table, list):
        raise InputError(f"{path}: meta.transducers must be a list, got {table!r}")
    return Samples(
        ranges,
        labels.astype(np.int8),
        stamps,
        grid,
        SensorLimits.from_json(meta.get("sensor")),
        meta,
        None if transducer is None else transducer.astype(np.int64),
        tuple(Transducer.from_json(t) for t in table),
    )


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file's bytes, read in blocks."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
