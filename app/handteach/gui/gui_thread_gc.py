"""Python's cyclic garbage is collected on the GUI thread only.

Left automatic, the collector runs in whichever thread happens to allocate: a tracker or
physics thread may then destroy a QWidget that a closed window left in a reference cycle, and
Qt's destructor and the GUI thread wait on each other (seen: the tracker thread blocked in
QObject::~QObject, the GUI thread in Shiboken's deletion of another widget). So automatic
collection is off and a timer on the GUI thread collects instead.

Collections pause the GUI thread, so they are kept small: the young generation is collected
every 100 ms (not every 0.5 s, when it had grown to a 9-29 ms pause at times), what exists
when the collector is installed (the modules and libraries loaded by then) is frozen out of
every later collection, and a full collection runs at most once a minute.
"""

from __future__ import annotations

import gc
import time

YOUNG_INTERVAL_S = 0.1
FULL_INTERVAL_S = 60.0

_collector: object | None = None


class _GuiThreadCollector:
    def __init__(self, interval_s: float) -> None:
        from PySide6 import QtCore

        self._threshold = gc.get_threshold()
        self._last_full_s = time.monotonic()
        gc.disable()
        gc.collect()
        gc.freeze()        # what the start-up made lives on: never scan it again
        self.timer = QtCore.QTimer()
        self.timer.timeout.connect(self.check)
        self.timer.start(int(interval_s * 1000))

    def check(self) -> None:
        young, middle, old = gc.get_count()
        if young <= self._threshold[0]:
            return
        if middle <= self._threshold[1]:
            gc.collect(0)
        elif old <= self._threshold[2] or time.monotonic() - self._last_full_s < FULL_INTERVAL_S:
            gc.collect(1)
        else:
            gc.collect(2)
            self._last_full_s = time.monotonic()


def collect_garbage_on_gui_thread(interval_s: float = YOUNG_INTERVAL_S) -> None:
    """Install once per process, from the GUI thread, after the QApplication exists."""
    global _collector
    if _collector is None:
        _collector = _GuiThreadCollector(interval_s)
