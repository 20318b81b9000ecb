"""The command-line interface: one module per command over the importable core.

Only this package imports typer and rich. A command registers on :data:`app` when its module is
imported; :func:`main` imports only the module of the command its arguments name (every one for
``--help`` or an unknown name), so ``sonarcal train`` does not pay for importing the log readers,
the maps and the simulator (0.5 s of its start-up, docs/fleet.md). ``app`` taken from this package
has every command.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Sequence
from typing import Any

# One BLAS thread unless the environment names a number of threads itself (any of the three),
# set before numpy loads: sonarcal's matrix products are small ((U, 20) @ (20, C), batches of
# 20 x 20 solves), and a second thread only contends for the cores (train from a fleet's
# statistics: 3.4 -> 2.6 s on a 2-core VM with one core busy; docs/models.md). Importing this
# package therefore changes the process's environment; extract's workers inherit it.
_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
if not any(name in os.environ for name in _BLAS_THREADS):
    os.environ.update(dict.fromkeys(_BLAS_THREADS, "1"))

from . import _app  # noqa: E402

__all__ = ["COMMANDS", "app", "main"]

COMMANDS = ("convert", "demo", "evaluate", "extract", "info", "plot", "simulate", "train")
"""Every command, each the name of its module here."""


def register(names: Sequence[str] = COMMANDS) -> None:
    """Import the modules of the commands ``names`` (each registers its command once)."""
    for name in names:
        importlib.import_module(f"{__name__}.{name}")


def main() -> None:
    """Entry point of the ``sonarcal`` script."""
    if "" in sys.argv[1:]:  # a path '' would be the current folder: read as a rosbag2 folder
        position = sys.argv.index("", 1)
        sys.stderr.write(
            f"error: argument {position} is empty (an unset shell variable?): give a path or a "
            "value\n"
        )
        raise SystemExit(2)
    words = [arg for arg in sys.argv[1:] if not arg.startswith("-")]  # root options take no value
    named = words[:1] if words and words[0] in COMMANDS else COMMANDS
    register(named)
    _app.terminate_cleanly()
    _app.app()


def __getattr__(name: str) -> Any:
    if name == "app":
        register()
        return _app.app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
