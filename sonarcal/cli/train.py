"""`sonarcal train`: not yet available (its issue has not landed)."""

from __future__ import annotations

import typer

from ..errors import SonarcalError
from ._app import app, friendly

_EXTRA = {"allow_extra_args": True, "ignore_unknown_options": True}


@app.command("train", context_settings=_EXTRA)
@friendly
def train_command(ctx: typer.Context) -> None:
    """Not yet available."""
    raise SonarcalError("`sonarcal train` is not yet available in this version")
