"""How the pure core reports progress without knowing about terminals.

Long-running functions take ``progress: ProgressFn`` (keyword) and call it with the work done so
far, the total, and a short status (for example the current validation loss). The CLI passes a rich
progress bar; library users pass nothing.
"""

from __future__ import annotations

from collections.abc import Callable

ProgressFn = Callable[[float, float, str], None]


def no_progress(completed: float, total: float, status: str = "") -> None:
    """The default :data:`ProgressFn`: ignore progress."""
