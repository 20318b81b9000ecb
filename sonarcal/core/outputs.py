"""Writing outputs safely: never over a user's file without ``--force``, never a partial file.

Every output is written to a temporary file in the target folder and renamed into place only once
it is complete, so an interrupted or failed run leaves the target name untouched.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from ..errors import OutputError
from .inputs import same_path, written_over


def check_output(path: Path, *, force: bool, inputs: Sequence[Path] = ()) -> None:
    """Refuse an output early, before any long work: it would write over one of ``inputs``
    (even with force: it destroys what the run reads), it exists (without force) or it cannot
    be made."""
    source = written_over(path, inputs)
    if source is not None:
        what = "also an input" if same_path(path, source) else f"inside the input folder {source}"
        raise OutputError(f"{path} is {what}: write the output to another file")
    if path.is_dir():
        raise OutputError(f"{path} is a folder; give a file name")
    if path.exists() and not path.is_file():
        raise OutputError(
            f"{path} is not a regular file (a device, pipe or socket): it is never replaced, "
            "even with --force; write the output to a file"
        )
    if path.exists() and not force:
        raise OutputError(f"{path} exists; pass --force to overwrite it")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"folder {folder} is not writable")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _describe(err: OSError, path: Path) -> str:
    if err.errno == errno.ENOSPC:
        return f"no space left on the device while writing {path}"
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return f"cannot write {path}: permission denied"
    return f"cannot write {path}: {err.strerror or err}"


@contextlib.contextmanager
def atomic_output(path: Path, *, force: bool) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` when the block succeeds.

    On any exception the temporary file is removed and ``path`` is left as it was. OS errors
    (disk full, permissions) become :class:`OutputError`.
    """
    path = Path(path)
    if path.is_symlink():  # write the file it names (the link stays), not a file over the link
        path = Path(os.path.realpath(path))
    check_output(path, force=force)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as err:
        raise OutputError(_describe(err, path)) from err
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        if not force and path.exists():
            raise OutputError(f"{path} appeared while writing; pass --force to overwrite it")
        os.replace(tmp, path)
    except OSError as err:
        raise OutputError(_describe(err, path)) from err
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
