"""A command's input paths, checked before any work: each read once, none written over."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError


def same_path(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file or folder (links and relative names resolved)."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet)
        return a.resolve() == b.resolve()


def files_named(*values: str | Path | None) -> list[Path]:
    """The values that name existing files (a ``--ring`` value may also be a built-in name)."""
    return [Path(v) for v in values if v is not None and Path(v).is_file()]


def written_over(output: Path, inputs: Sequence[Path]) -> Path | None:
    """The input that writing ``output`` would destroy or change: ``output`` itself, or an input
    folder (a rosbag2 folder, read file by file: a new file there joins the recording) that
    would hold ``output``."""
    for path in inputs:
        if same_path(output, path):
            return path
        if path.is_dir() and output.resolve().is_relative_to(path.resolve()):
            return path
    return None


def require_distinct(paths: Sequence[Path]) -> None:
    """Raises InputError if one input is given twice, or a file with the folder that holds it
    (its data would count twice: appended logs fuse or label every reading twice, pooled samples
    weigh twice)."""
    for later, path in enumerate(paths):
        for first in range(later):
            if same_path(paths[first], path):
                raise InputError(
                    f"{path} is given twice (inputs {first + 1} and {later + 1}): give each "
                    "input once"
                )
            inner, outer = sorted((paths[first], path), key=lambda p: p.is_dir())
            if (
                inner.is_file()
                and outer.is_dir()
                and inner.resolve().is_relative_to(outer.resolve())
            ):
                raise InputError(
                    f"{inner} is a file of the input folder {outer} (inputs {first + 1} and "
                    f"{later + 1}): give one of them"
                )


def repeated(keyed: Sequence[tuple[str | None, str]]) -> list[tuple[str, str, str]]:
    """``(key, first, later)`` for each item whose key (a sha256) an earlier, different item has
    (a log copied under another name and read with its original); None keys never repeat."""
    first: dict[str, str] = {}
    found = []
    for key, item in keyed:
        if key is None:
            continue
        earlier = first.setdefault(key, item)
        if earlier != item:
            found.append((key, earlier, item))
    return found
