"""Keep what native libraries print on stdout off the program's own stdout.

PyBullet prints its build time and URDF warnings straight to file descriptor 1, which
would corrupt ``--json`` output; this sends them to stderr for the span of a block.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def native_stdout_to_stderr() -> Iterator[None]:
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:          # no real stdout (embedded, some test runners): nothing to guard
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
