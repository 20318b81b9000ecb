"""The command-line interface: one module per command over the importable core.

Only this package imports typer and rich.
"""

from __future__ import annotations

from . import convert, demo, evaluate, extract, info, plot, simulate, train  # noqa: F401 (register)
from ._app import app

__all__ = ["app", "main"]


def main() -> None:
    """Entry point of the ``sonarcal`` script."""
    app()
