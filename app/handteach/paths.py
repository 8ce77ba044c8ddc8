"""Where handteach finds its robots, resources and the user's files."""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

from platformdirs import user_config_dir, user_data_dir

_PACKAGE_DIR = Path(__file__).resolve().parent
# In a source checkout robots/ and resources/ sit at the repository root (app/ is the
# source root); in a built wheel they are shipped inside the package as _share/.
_CANDIDATE_ROOTS = (_PACKAGE_DIR.parents[1], _PACKAGE_DIR / "_share")


def _share_dir(name: str) -> Path:
    for root in _CANDIDATE_ROOTS:
        candidate = root / name
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"handteach data folder '{name}' not found next to the package")


def robots_dir() -> Path:
    return Path(os.environ["HANDTEACH_ROBOTS_DIR"]) if "HANDTEACH_ROBOTS_DIR" in os.environ else _share_dir(
        "robots"
    )


def resources_dir() -> Path:
    return _share_dir("resources")


def scenes_dir() -> Path:
    return resources_dir() / "scenes"


def user_data_path() -> Path:
    """Demonstrations, calibrations; HANDTEACH_DATA_DIR overrides (tests, shared lab machines)."""
    override = os.environ.get("HANDTEACH_DATA_DIR")
    return Path(override) if override else Path(user_data_dir("handteach", appauthor=False))


def user_config_path() -> Path:
    override = os.environ.get("HANDTEACH_CONFIG_DIR")
    return Path(override) if override else Path(user_config_dir("handteach", appauthor=False))


def shared_data_path() -> Path:
    """Reference videos beside the checkout (../shared/data); HANDTEACH_SHARED_DATA overrides."""
    override = os.environ.get("HANDTEACH_SHARED_DATA")
    return Path(override) if override else _PACKAGE_DIR.parents[2] / "shared" / "data"


class UnwritableFolderError(OSError):
    """A folder that cannot take a new file; the message names it and says why."""


def check_writable_folder(folder: Path, create: bool = False) -> Path:
    """Refuse a folder a file cannot be written into, before any work starts.

    ``create``: a missing folder is fine if it can be made (the user's own data folders,
    made by the first file written there); otherwise it must exist (an output path the user
    typed). Nothing is created here: the check writes and removes a probe file in the folder
    or in its nearest existing ancestor, the only test that holds for every file system and
    user (root included).
    """
    folder = Path(folder)
    probe_in = folder
    if not folder.is_dir():
        if folder.exists():
            raise UnwritableFolderError(f"{folder} is not a folder")
        if not create:
            raise UnwritableFolderError(f"folder {folder} does not exist")
        probe_in = folder.parent
        while not probe_in.exists() and probe_in != probe_in.parent:
            probe_in = probe_in.parent
        if not probe_in.is_dir():
            raise UnwritableFolderError(f"cannot create folder {folder}: {probe_in} is a file, not a folder")
    probe = probe_in / f".handteach-write-check-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        where = f"into {folder}" if probe_in == folder else f"folder {folder}"
        raise UnwritableFolderError(f"cannot write {where}: {exc.strerror or exc}") from None
    return folder


# the write errors that mean no more room, in the words a message uses
OUT_OF_ROOM = {errno.ENOSPC: "disk full", errno.EFBIG: "file-size limit reached", errno.EDQUOT: "disk quota exceeded"}


def out_of_room(exc: BaseException) -> str | None:
    """"disk full" (or the limit's name) when exc is a write that failed for want of room, else None."""
    return OUT_OF_ROOM.get(exc.errno) if isinstance(exc, OSError) and exc.errno is not None else None


def free_space_text(folder: Path) -> str:
    """How much room the file system holding folder has left, for a message ("12.3 MB free")."""
    probe = Path(folder)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        free_b = shutil.disk_usage(probe).free
    except OSError:
        return "free space unknown"
    return f"{free_b / 1e6:.1f} MB free"
