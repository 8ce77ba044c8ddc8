"""A small file system of its own for a test (a tmpfs): writes past its size fail with ENOSPC, as
on a full disk; mounted read-only, every write fails with EROFS. Needs the right to mount (root)."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest


@contextmanager
def small_filesystem(folder: Path, size_kb: int, read_only: bool = False) -> Iterator[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    options = f"size={size_kb}k" + (",ro" if read_only else "")
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)],
                          capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a small file system here: {made.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


def grow(folder: Path, size_kb: int) -> None:
    """Make room: the same file system, larger (its files stay)."""
    subprocess.run(["mount", "-o", f"remount,size={size_kb}k", str(folder)], check=True)
