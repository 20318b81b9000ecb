"""What one conversion is asked to do (:class:`ConvertOptions`) and holds (:class:`ConvertRun`).

Its own module so that :mod:`sonarcal.maps.convert`, which fills a run, and
:mod:`sonarcal.maps.summary`, which reports on it, both import it and not each other.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from ..core.ring import Ring
from ..errors import InputError
from ..logs.tf import StaticTree
from ..logs.topics import BASE_FRAME, ODOM_FRAME, ODOM_TOPIC, RANGE_TOPIC
from ..logs.totals import StreamTotals
from ..models.modelfile import TrainedModel
from .classical import CLASSICAL
from .evidence import READING_PRIORS, ReadingPrior, RoutedEvidence
from .fusion import OdomMap
from .gridswriter import GridsWriter
from .mapfusion import Adaptation, AdaptSettings, MapFusion
from .novelty import ReadingNovelty
from .serving import ModelSet
from .truthstream import TruthStream

COMPARABLE = ("gaussian", "histogram", "base_rate", "prior", *CLASSICAL)
SENSOR_MODELS = ("network", *COMPARABLE)
Fusion = Literal["model", "plain"]
FUSIONS: tuple[Fusion, ...] = ("model", "plain")


@dataclass(frozen=True)
class ConvertOptions:
    """What ``sonarcal convert`` was asked to do (its flags); validated when built."""

    range_topic: str | tuple[str, ...] = RANGE_TOPIC  # names or globs
    ring: str | None = None  # --ring NAME|FILE.toml
    odom_topic: str = ODOM_TOPIC
    sensor_model: str = "network"
    map_cells: int = 64
    adapt: bool = False
    adapt_learning_rate: float = AdaptSettings.learning_rate
    adapt_min_confidence: float = AdaptSettings.min_confidence
    adapt_min_observations: int = AdaptSettings.min_observations
    adapt_min_disagreement: float = AdaptSettings.min_disagreement
    adapt_min_travel: float = AdaptSettings.min_travel
    adapt_min_turn: float = AdaptSettings.min_turn
    compare: tuple[str, ...] = ()
    max_is_no_echo: bool = False
    strict: bool = False
    reading_prior: ReadingPrior = "readings"
    fusion: Fusion = "model"
    temper: float | None = None
    max_gap_s: float = 1.0
    map_period_s: float = 1.0
    tf_period_s: float = 0.2
    max_map_cells: int = 4096

    def __post_init__(self) -> None:
        if not (isinstance(self.map_cells, int) and 2 <= self.map_cells <= 1024):
            raise InputError(f"--map-cells must be an integer in [2, 1024], got {self.map_cells}")
        if self.sensor_model not in SENSOR_MODELS:
            raise InputError(
                f"--sensor-model takes {', '.join(SENSOR_MODELS)}; got {self.sensor_model!r}"
            )
        if self.adapt and self.sensor_model != "network":
            raise InputError("--adapt adapts the network: it needs --sensor-model network")
        for name in self.compare:
            if name not in COMPARABLE:
                raise InputError(f"--compare takes {', '.join(COMPARABLE)}; got {name!r}")
        if self.reading_prior not in READING_PRIORS:
            raise InputError(f"--reading-prior takes {' or '.join(READING_PRIORS)}")
        if self.fusion not in FUSIONS:
            raise InputError(f"--fusion takes {' or '.join(FUSIONS)}, got {self.fusion!r}")
        if self.temper is not None and not 0.0 < self.temper <= 1.0:
            raise InputError(f"--temper must be in (0, 1], got {self.temper}")
        for key in ("max_gap_s", "map_period_s", "tf_period_s"):
            if not getattr(self, key) > 0:
                raise InputError(f"{key} must be positive, got {getattr(self, key)}")
        if self.max_map_cells < 64:
            raise InputError(f"max_map_cells must be >= 64, got {self.max_map_cells}")
        self.adapt_settings()  # validates the adaptation's parameters

    def adapt_settings(self) -> AdaptSettings:
        return AdaptSettings(
            self.adapt_learning_rate,
            self.adapt_min_confidence,
            self.adapt_min_observations,
            self.adapt_min_disagreement,
            self.adapt_min_travel,
            self.adapt_min_turn,
        )

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["compare"] = list(self.compare)
        if not isinstance(self.range_topic, str):
            out["range_topic"] = list(self.range_topic)
        return out


@dataclass
class ConvertRun:
    """Everything shared by the inputs of one conversion (internal)."""

    model: TrainedModel
    options: ConvertOptions
    grids: GridsWriter
    fusion: MapFusion
    network: RoutedEvidence
    compare: dict[str, tuple[RoutedEvidence, OdomMap]]
    adaptation: Adaptation | None
    novelty: ReadingNovelty | None
    models: ModelSet
    truth: TruthStream = field(default_factory=TruthStream)
    tree: StaticTree = field(default_factory=StaticTree)
    totals: StreamTotals = field(default_factory=StreamTotals)
    converted: int = 0
    no_odometry: int = 0
    ring: Ring | None = None
    first_reading: dict[str, int] = field(default_factory=dict)  # sensor frame → log time
    per_sensor: dict[str, int] = field(default_factory=dict)  # sensor frame → readings fused
    last_time_ns: int | None = None
    frames: tuple[str, str] = (ODOM_FRAME, BASE_FRAME)
    notes: list[str] = field(default_factory=list)  # warnings about the inputs (their order)
