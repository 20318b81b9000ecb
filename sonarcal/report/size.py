"""A figure's size: inches and dots per inch, validated once; what drawing and the figures share.

Its own module, free of matplotlib, so that :mod:`sonarcal.report.figures` (the pure figures) need
not import :mod:`sonarcal.report.drawing` (which imports the figures when it draws).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import InputError

DEFAULT_DPI = 100


@dataclass(frozen=True)
class FigureSize:
    """Width and height in inches and dots per inch; ``None`` takes the figure's default."""

    width: float | None = None
    height: float | None = None
    dpi: int = DEFAULT_DPI

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if value is not None and not (0.5 <= value <= 100):
                raise InputError(f"figure {name} must be in [0.5, 100] inches, got {value}")
        if not 10 <= self.dpi <= 1200:
            raise InputError(f"dpi must be in [10, 1200], got {self.dpi}")

    def resolve(self, width: float, height: float) -> tuple[float, float]:
        """(width, height) inches: the given ones, else the defaults."""
        return (self.width or width, self.height or height)


DEFAULT_SIZE = FigureSize()
