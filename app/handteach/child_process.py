"""Child processes that start from a clean interpreter path, whatever other threads are importing.

A spawned child gets the parent's ``sys.path`` as it is at the moment of the spawn. OpenCV's
loader puts its own package folders at the front of ``sys.path`` while ``cv2`` is being
imported and restores the list afterwards; a child spawned in that moment (the simulator's,
while the tracking thread imports ``cv2`` for the default source) found OpenCV's ``typing``
package before the standard library's and died importing numpy. A folder that is a package, or
lies inside one, is never an import root, so it is left out of every child's path here.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.spawn
import os
import threading
from collections.abc import Callable, Iterable
from typing import Any

_install_lock = threading.Lock()
_installed = False


def _inside_a_package(folder: str) -> bool:
    """Whether folder, or a folder above it, holds an ``__init__.py`` (it is part of a package)."""
    if not folder:
        return False    # "" is the current folder: the interpreter's own choice
    path = os.path.abspath(folder)
    for _ in range(3):  # the loaders that do this go at most two levels into their package
        if os.path.isfile(os.path.join(path, "__init__.py")):
            return True
        parent = os.path.dirname(path)
        if parent == path:
            break
        path = parent
    return False


def clean_import_path(paths: Iterable[str]) -> list[str]:
    """paths without package folders (and the folders inside them), each entry once, in order."""
    seen: set[str] = set()
    clean: list[str] = []
    for entry in paths:
        if entry in seen or _inside_a_package(entry):
            continue
        seen.add(entry)
        clean.append(entry)
    return clean


def install_clean_spawn() -> None:
    """From now on every spawned child of this process starts with :func:`clean_import_path` of
    the path. Idempotent; the application calls it at its start, each spawning device again."""
    global _installed
    with _install_lock:
        if _installed:
            return
        original: Callable[[str], dict[str, Any]] = multiprocessing.spawn.get_preparation_data

        def preparation_data(name: str) -> dict[str, Any]:
            data = original(name)
            if "sys_path" in data:
                data["sys_path"] = clean_import_path(list(data["sys_path"]))
            return data

        multiprocessing.spawn.get_preparation_data = preparation_data  # type: ignore[assignment]
        _installed = True


def spawn_context() -> multiprocessing.context.SpawnContext:
    """The spawn start method with clean child paths (fork is unsafe with Qt's and the tracker's threads)."""
    install_clean_spawn()
    return multiprocessing.get_context("spawn")


