"""Which files make up a log: a single file, a rosbag2 folder, or a folder of ``.mcap`` files."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from ....errors import LogError, unreadable

STORAGE_SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}


@dataclass(frozen=True)
class BagFiles:
    """The input files of a log in reading order, plus what the folder itself says."""

    files: list[Path]
    distro_hint: str | None = None
    notes: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # listed in metadata.yaml, not present


def natural_key(path: Path) -> list[object]:
    """Sort key for ``bag_2.mcap`` before ``bag_10.mcap``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _load_metadata(meta: Path) -> dict[str, object]:
    try:
        doc = YAML(typ="safe", pure=True).load(meta.read_text(encoding="utf-8"))
    except OSError as err:
        raise LogError(unreadable(meta, err)) from err
    except (UnicodeDecodeError, YAMLError) as err:
        raise LogError(f"{meta} cannot be read as YAML: {err}") from err
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise LogError(f"{meta} is not a rosbag2 metadata file (no rosbag2_bagfile_information)")
    return info


def bag_files(folder: Path) -> BagFiles:
    """The files of a rosbag2 folder, in the order its ``metadata.yaml`` lists them.

    Without ``metadata.yaml`` the folder's ``*.mcap`` (else ``*.db3``) files are read in name order.
    Files the metadata lists but that are missing, and data files it does not list (a recording
    that was interrupted before it updated the metadata), are reported in ``notes``.
    """
    meta = folder / "metadata.yaml"
    try:
        present = sorted(
            (p for p in folder.iterdir() if p.suffix in (".mcap", ".db3") and p.is_file()),
            key=natural_key,
        )
    except OSError as err:
        raise LogError(unreadable(folder, err)) from err
    if not meta.exists():
        mcaps = [p for p in present if p.suffix == ".mcap"] or present
        if not mcaps:
            raise LogError(f"{folder} is a folder without metadata.yaml and without .mcap files")
        return BagFiles(
            mcaps,
            notes=[
                f"{folder.name}: the folder has no metadata.yaml: read its {len(mcaps)} "
                f"{mcaps[0].suffix} file(s) in name order"
            ],
        )
    info = _load_metadata(meta)
    storage = info.get("storage_identifier")
    if storage not in STORAGE_SUFFIX:
        raise LogError(f"{meta}: storage_identifier {storage!r} is not one of mcap, sqlite3")
    if info.get("compression_mode") or info.get("compression_format"):
        raise LogError(
            f"{folder} is a compressed bag ({info.get('compression_mode')} "
            f"{info.get('compression_format')}): decompress it first with `ros2 bag decompress`"
        )
    listed = info.get("relative_file_paths")
    if not isinstance(listed, list) or not all(isinstance(p, str) for p in listed):
        raise LogError(f"{meta}: relative_file_paths is not a list of file names")
    distro = info.get("ros_distro")
    hint = distro if isinstance(distro, str) and distro != "rosbags" else None
    files: list[Path] = []
    notes: list[str] = []
    missing: list[str] = []
    for rel in listed:
        candidates = [folder / rel, folder / Path(rel).name]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            missing.append(rel)
        elif found not in files:
            files.append(found)
    extra = [p for p in present if p.suffix == STORAGE_SUFFIX[str(storage)] and p not in files]
    if extra:
        names = ", ".join(p.name for p in extra)
        notes.append(
            f"{folder.name}: {names} not listed in metadata.yaml (the recording was interrupted?): "
            "read after the listed files"
        )
        files += extra
    if not files:
        raise LogError(f"{folder}: none of the files its metadata.yaml lists exists")
    return BagFiles(files, hint, notes, missing)
