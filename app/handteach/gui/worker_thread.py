"""What every GUI worker shares: the signal-rate cap, a one-slot mailbox, the thread shutdown.

Everything that can block runs on a worker, off the GUI thread: the device (``device_worker``),
the camera and tracker (``tracking_worker``), the teach machine and live loop
(``control_worker``). Widgets only receive signals; the GUI thread never waits on a camera,
model, solver, disk or network. ``shutdown()`` on each worker ends its thread.
"""

from __future__ import annotations

import threading

import shiboken6
from PySide6 import QtCore

MAX_SIGNAL_HZ = 60.0


def end_worker_thread(worker: QtCore.QObject, thread: QtCore.QThread, timeout_ms: int) -> None:
    """Run the worker's ``_shutdown_in_thread`` slot on its own thread, then end that thread."""
    # a thread (or worker) whose Qt object is gone already ended with it (a window closed at exit)
    if not (shiboken6.isValid(thread) and shiboken6.isValid(worker)) or not thread.isRunning():
        return
    QtCore.QMetaObject.invokeMethod(worker, "_shutdown_in_thread", QtCore.Qt.ConnectionType.BlockingQueuedConnection)
    thread.quit()
    thread.wait(timeout_ms)


class LatestValue:
    """A one-slot mailbox: the consumer always gets the newest value, older ones are dropped."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value: object = None
        self._has = False

    def put(self, value: object) -> bool:
        """Store; True if the slot was empty (the consumer needs a wake-up)."""
        with self._lock:
            was_empty = not self._has
            self._value, self._has = value, True
            return was_empty

    def take(self) -> tuple[bool, object]:
        with self._lock:
            value, has = self._value, self._has
            self._value, self._has = None, False
            return has, value
