"""Who commands the arm now: a replay takes the arm, and nothing else reaches it meanwhile.

Live control and a replay run on different threads and both command the same device. A replay
started with P must own the arm: a live command (or a live hold, which stops the arm) that
slipped in between two of its steps moved the arm off the replay's plan, and its drift watchdog
stopped it. Whoever commands checks here under one lock, so once a replay has taken the arm no
other command is in flight or can start until it gives the arm back.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager


class ArmControl:
    """The arm's one commander at a time (``None``: anyone may command, as live control does)."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._owner: str | None = None
        self.refused: dict[str, int] = {}    # commands turned away while another owned the arm, by who

    @property
    def owner(self) -> str | None:
        return self._owner

    def take(self, who: str) -> None:
        """Own the arm from now on; waits for a command in flight from anyone else to end."""
        with self._lock:
            if self._owner not in (None, who):
                raise RuntimeError(f"the arm is commanded by {self._owner}")
            self._owner = who

    def release(self, who: str) -> None:
        with self._lock:
            if self._owner == who:
                self._owner = None

    @contextmanager
    def commanding(self, who: str) -> Iterator[bool]:
        """``with control.commanding("live") as allowed:`` send only when allowed. The lock is held
        for the block, so a take() waits until the command has gone out."""
        with self._lock:
            allowed = self._owner in (None, who)
            if not allowed:
                self.refused[who] = self.refused.get(who, 0) + 1
            yield allowed
