"""Deterministic, pickle-free ``.npz`` files with a JSON ``meta`` entry (samples, statistics,
models, maps).

``numpy.savez`` stamps each member with the wall-clock time, so two identical runs would give
different bytes; this writer fixes the timestamps. Reading never unpickles (``allow_pickle=False``):
a file from someone else cannot execute code, and an object array in it is refused.
"""

from __future__ import annotations

import io
import json
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, unreadable
from .outputs import atomic_output

_FIXED_TIME = (1980, 1, 1, 0, 0, 0)
KINDS = ("samples", "stats", "model", "maps")
"""The ``meta.kind`` of the files sonarcal writes: extract's, extract --stats', train's, convert
--npz's."""
MAPS_FORMAT_VERSION = 1
"""``convert --npz``'s maps file (written by :mod:`sonarcal.maps.summary`, read by ``info``)."""

_UNREADABLE = (OSError, zipfile.BadZipFile, EOFError, zlib.error)
"""What reading a damaged ``.npz`` raises (``zlib.error``: a member whose deflate stream is bad)."""


def write_npz(
    path: Path, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any], *, force: bool
) -> None:
    """Write ``arrays`` and ``meta`` (as a JSON string entry) to ``path`` atomically."""
    with (
        atomic_output(Path(path), force=force) as tmp,
        zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive,
    ):
        members = dict(arrays)
        members["meta"] = np.array(json.dumps(meta, sort_keys=True, allow_nan=False))
        for name in sorted(members):
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.asarray(members[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_FIXED_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, buffer.getvalue())


def read_npz(
    path: Path, *, kind: str, max_version: int, meta_only: bool = False
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a sonarcal ``.npz`` of ``kind`` ("samples", "stats" or "model").

    Returns:
        ``(arrays, meta)``: every entry but ``meta`` as an array (none with ``meta_only``: only
        the small ``meta`` entry is decompressed), and ``meta`` parsed.

    Raises:
        InputError: not a readable npz, an object array, no valid ``meta``, another kind, or a
            ``format_version`` newer than ``max_version``.
    """
    arrays, meta = _read(Path(path), f"sonarcal {kind}", meta_only=meta_only)
    if meta.get("kind") != kind:
        raise InputError(
            f"{path} is not a sonarcal {kind} file (it says kind={meta.get('kind')!r})"
        )
    version = meta.get("format_version")
    if not isinstance(version, int):
        raise InputError(f"{path} has no integer format_version in its meta")
    if version > max_version:
        raise InputError(
            f"{path} has format_version {version}, newer than this sonarcal reads ({max_version}); "
            "upgrade sonarcal"
        )
    return arrays, meta


def npz_kind(path: Path) -> str | None:
    """What a sonarcal ``.npz`` says it is: its ``meta.kind`` (one of :data:`KINDS` for the files
    sonarcal writes; None when the meta names none).

    Raises:
        InputError: not a readable npz, or no valid ``meta``.
    """
    kind = npz_meta(path).get("kind")
    return kind if isinstance(kind, str) else None


def npz_meta(path: Path) -> dict[str, Any]:
    """The parsed ``meta`` of a sonarcal ``.npz`` (only that entry decompressed).

    Raises:
        InputError: not a readable npz, or no valid ``meta``.
    """
    return _read(Path(path), "sonarcal", meta_only=True)[1]


def _read(
    path: Path, what: str, *, meta_only: bool
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays (none with ``meta_only``) and the parsed ``meta`` object of a ``what`` file."""
    if not path.is_file():
        raise InputError(f"{path} does not exist or is not a file")
    try:
        with path.open("rb") as stream:
            is_zip = zipfile.is_zipfile(stream)
    except OSError as err:
        raise InputError(unreadable(path, err)) from err
    if not is_zip:
        raise InputError(f"{path} is not a readable .npz file (not a zip archive)")
    try:
        with np.load(path, allow_pickle=False) as archive:
            names = [n for n in archive.files if n == "meta" or not meta_only]
            arrays = {name: archive[name] for name in names}
    except ValueError as err:
        if "pickle" in str(err).lower():
            raise InputError(f"{path} holds an object array; refusing to unpickle it") from err
        raise InputError(f"{path} is not a readable .npz file: {err}") from err
    except _UNREADABLE as err:
        raise InputError(f"{path} is not a readable .npz file ({err})") from err
    if "meta" not in arrays or arrays["meta"].dtype.kind != "U" or arrays["meta"].ndim != 0:
        raise InputError(f"{path} is not a {what} file (no 'meta' entry)")
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except json.JSONDecodeError as err:
        raise InputError(f"{path}: its 'meta' entry is not valid JSON ({err})") from err
    if not isinstance(meta, dict):
        raise InputError(f"{path} is not a {what} file (its 'meta' is not a JSON object)")
    return arrays, meta
