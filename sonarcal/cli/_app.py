"""The typer application object and what every command shares.

Commands live one per module (``sonarcal/cli/<command>.py``) and register on :data:`app`. Each
wraps its body in :func:`friendly`, which turns a :class:`~sonarcal.errors.SonarcalError` into one
line ``error: …`` on stderr and exit code 1 (``--debug`` shows the traceback instead). Every float
flag is a :func:`float_option`: finite numbers only. Every path is declared ``readable=False``:
typer's check would be a usage error; sonarcal's readers say ``<path> cannot be read: <why>``.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import signal
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Annotated, Any, ParamSpec, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from .._version import __version__
from ..core.progress import ProgressFn, no_progress
from ..errors import SonarcalError

if TYPE_CHECKING:  # a type only: importing the log readers would slow every command's start
    from ..logs.totals import Dropped

app = typer.Typer(
    name="sonarcal",
    help="Learn a range sensor's inverse sensor model from a robot's own ROS 2 logs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

# flags that several commands take, declared once
RangeTopicOption = Annotated[str, typer.Option("--range-topic", help="sensor_msgs/Range topic.")]
OdomTopicOption = Annotated[str, typer.Option("--odom-topic", help="nav_msgs/Odometry topic.")]
RangeTopicsOption = Annotated[
    list[str] | None,
    typer.Option(
        "--range-topic",
        help="Range source: a sensor_msgs/Range topic or glob ('/sonar/*'), a PointCloud, "
        "PointCloud2 or p2os SonarArray ring topic; repeatable. Default /sonar/range.",
    ),
]
RingOption = Annotated[
    str | None,
    typer.Option(
        "--ring",
        help="Ring geometry for transducers without a transform: pioneer3dx, "
        "pioneer3dx-front or a ring FILE.toml (docs/logs.md#sonar-rings).",
    ),
]


def float_option(
    *names: str,
    help: str,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
) -> Any:
    """A float flag that takes finite numbers in [lo, hi] only (above ``lo`` if ``lo_open``);
    anything else is a usage error.

    Its own parser, not typer's ``min``/``max``: those let ``inf`` through (and, in typer 0.29,
    answer ``nan`` with "greater than or equal to"), and this works the same in every typer.
    """
    above, below = (">", "<") if lo_open else (">=", "<=")
    bounds = (
        f"{lo}{below}x<={hi}" if lo is not None and hi is not None
        else f"x{above}{lo}" if lo is not None
        else f"x<={hi}" if hi is not None
        else ""
    )  # fmt: skip

    def parse(value: str | float) -> float:
        try:
            number = float(value)
        except ValueError:
            raise typer.BadParameter(f"must be a number, got {value!r}") from None
        if not math.isfinite(number):
            raise typer.BadParameter(f"must be a finite number, got {value!r}")
        too_low = lo is not None and (number <= lo if lo_open else number < lo)
        if too_low or (hi is not None and number > hi):
            raise typer.BadParameter(f"{value} is not in the range {bounds}")
        return number

    parse.__name__ = "float"  # the value's name in the help
    return typer.Option(*names, parser=parse, help=f"{help} [{bounds}]" if bounds else help)


def names_given(
    values: Sequence[str] | None, flag: str, choices: Sequence[str] | None = None
) -> tuple[str, ...]:
    """The names given to ``flag``, repeatable and comma-separated, in order, each once.

    Raises:
        typer.BadParameter: a name not among ``choices`` (when given).
    """
    names = [name.strip() for item in values or () for name in item.split(",") if name.strip()]
    unknown = [name for name in names if choices is not None and name not in choices]
    if unknown:
        known = ", ".join(choices or ())
        raise typer.BadParameter(f"unknown {unknown[0]!r}: choose from {known}", param_hint=flag)
    return tuple(dict.fromkeys(names))


METRICS = (("brier", "Brier"), ("log_loss", "log-loss"), ("ece", "ECE"))
"""The scores tables show: (key in the scores, heading)."""

stdout = Console(highlight=False, soft_wrap=True)
stderr = Console(stderr=True, highlight=False, soft_wrap=True)
_debug = {"on": False}

P = ParamSpec("P")
R = TypeVar("R")


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"sonarcal {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version_callback, is_eager=True, help="Print the version."
        ),
    ] = False,
    debug: Annotated[
        bool, typer.Option("--debug", help="Show a traceback instead of a one-line error.")
    ] = False,
) -> None:
    """sonarcal: simulate → extract → train → convert, plot."""
    _debug["on"] = debug


class Terminated(BaseException):
    """SIGTERM arrived (``kill``, ``timeout``, a batch system's time limit): unwound like Ctrl-C,
    so that no temporary output stays behind."""


def terminate_cleanly() -> None:
    """Make SIGTERM raise :class:`Terminated` in this process (a worker forked from it dies of
    the signal as before: its pool or cluster reports it)."""
    pid = os.getpid()

    def handler(signum: int, _frame: Any) -> None:
        if os.getpid() != pid:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        raise Terminated

    signal.signal(signal.SIGTERM, handler)


def friendly(command: Callable[P, R]) -> Callable[P, R]:
    """Run a command body, turning a SonarcalError into ``error: …`` and exit code 1."""

    @functools.wraps(command)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return command(*args, **kwargs)
        except SonarcalError as err:
            if _debug["on"]:
                raise
            message = " ".join(str(err).split()) or type(err).__name__
            stderr.print(f"error: {message}", markup=False)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            stderr.print("error: interrupted; no output was written", markup=False)
            raise typer.Exit(130) from None
        except Terminated:
            stderr.print("error: terminated (SIGTERM); no output was written", markup=False)
            raise typer.Exit(143) from None

    return wrapper


def dropped_rows(dropped: Dropped) -> list[tuple[str, int]]:
    """The summary table's rows of what was dropped, by reason (extract, convert)."""
    return [
        ("dropped: NaN", dropped.nan),
        ("dropped: outside limits", dropped.out_of_limits),
        ("dropped: no odometry", dropped.no_odometry),
        ("dropped: out of order", dropped.out_of_order),
        ("dropped: duplicate", dropped.duplicate),
    ]


def warn(messages: Sequence[str]) -> None:
    """Print each warning on stderr as ``warning: …``."""
    for message in messages:
        stderr.print(f"warning: {message}", markup=False)


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def print_json(summary: Mapping[str, Any]) -> None:
    """The ``--json`` summary: one JSON object on stdout (non-finite numbers become null)."""
    typer.echo(json.dumps(_jsonable(summary), sort_keys=False))


def print_table(title: str, rows: Sequence[tuple[str, Any]]) -> None:
    """A two-column summary table on stdout."""
    table = Table(title=escape(title), show_header=False, title_justify="left")
    table.add_column("what", style="bold")
    table.add_column("value", justify="right")
    for name, value in rows:
        table.add_row(escape(name), escape(_format(value)))
    stdout.print(table)


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, int):
        return f"{value:,}"
    return str(value)


@contextlib.contextmanager
def progress_bar(description: str, *, enabled: bool = True) -> Iterator[ProgressFn]:
    """A rich progress bar on stderr, yielded as a core :data:`ProgressFn`.

    Shown only when stderr is a terminal, so logs and pipes get no control characters.
    """
    if not (enabled and stderr.is_terminal):
        yield no_progress
        return
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[status]}"),
    )
    with Progress(*columns, console=stderr, transient=True) as bar:
        task = bar.add_task(description, total=None, status="")

        def update(completed: float, total: float, status: str = "") -> None:
            bar.update(task, completed=completed, total=total, status=status)

        yield update
