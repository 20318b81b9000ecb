"""The CLI reference (``docs/cli.md``), generated from the typer app itself.

``python -m sonarcal.cli.reference`` prints it; ``python -m sonarcal.cli.reference docs/cli.md``
writes it. A test fails when the committed file differs from what the app says.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer.main

from . import app

ORDER = ("simulate", "extract", "train", "evaluate", "convert", "plot", "demo", "info")
_HEADER = """# Command-line reference

Generated from the commands themselves by `python -m sonarcal.cli.reference docs/cli.md`; a test
keeps it current. Every command also has `--help`. Exit codes: 0 success, 1 an input or output
problem explained in one `error:` line on stderr, 2 a usage error. A number flag takes finite
numbers only (`inf` or `nan` is a usage error). Progress bars go to stderr (only on a terminal),
summaries to stdout; `--json` prints the summary as one JSON object instead.
"""


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _command(name: str, command: Any, parent: Any) -> list[str]:
    ctx = command.make_context(name, [], parent=parent, resilient_parsing=True)
    usage = " ".join(["sonarcal", name, *command.collect_usage_pieces(ctx)])
    help_text = (command.help or "").strip()
    lines = [f"## `sonarcal {name}`", "", " ".join(help_text.split()), "", "```", usage, "```", ""]
    rows = []
    for param in command.get_params(ctx):
        record = param.get_help_record(ctx)
        if param.param_type_name == "argument":
            metavar = param.metavar or param.name.upper()
            rows.append((metavar, (param.help or "") + ("" if param.required else " [optional]")))
        elif record is not None and "--help" not in param.opts:
            rows.append((record[0], record[1]))
    if rows:
        lines += ["| argument or option | meaning |", "|---|---|"]
        lines += [f"| `{_cell(a)}` | {_cell(b)} |" for a, b in rows]
        lines.append("")
    return lines


def cli_reference() -> str:
    """The whole reference as Markdown."""
    group = typer.main.get_command(app)
    root = group.make_context("sonarcal", [], resilient_parsing=True)
    commands = dict(group.commands)  # type: ignore[attr-defined]
    names = [n for n in ORDER if n in commands] + sorted(set(commands) - set(ORDER))
    lines = [_HEADER, "| command | what it does |", "|---|---|"]
    for name in names:
        summary = " ".join((commands[name].help or "").split())
        lines.append(f"| [`{name}`](#sonarcal-{name}) | {_cell(summary)} |")
    lines += [
        "",
        "Options of `sonarcal` itself: `--version` prints the version, `--debug` shows a "
        "traceback instead of a one-line error.",
        "",
    ]
    for name in names:
        lines += _command(name, commands[name], root)
    return "\n".join(lines).rstrip() + "\n"


def main(argv: list[str] | None = None) -> None:
    """Print the reference, or write it to the path given."""
    args = sys.argv[1:] if argv is None else argv
    text = cli_reference()
    if args:
        Path(args[0]).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)


if __name__ == "__main__":
    main()
