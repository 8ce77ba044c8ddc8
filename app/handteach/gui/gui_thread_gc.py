"""Python's cyclic garbage is collected on the GUI thread only.

Left automatic, the collector runs in whichever thread happens to allocate: a tracker or
physics thread may then destroy a QWidget that a closed window left in a reference cycle, and
Qt's destructor and the GUI thread wait on each other (seen: the tracker thread blocked in
QObject::~QObject, the GUI thread in Shiboken's deletion of another widget). So automatic
collection is off and a timer on the GUI thread collects instead (pyqtgraph's GarbageCollector).
"""

from __future__ import annotations

_collector: object | None = None


def collect_garbage_on_gui_thread(interval_s: float = 0.5) -> None:
    """Install once per process, from the GUI thread, after the QApplication exists."""
    global _collector
    if _collector is None:
        from pyqtgraph.util.garbage_collector import GarbageCollector

        _collector = GarbageCollector(interval=interval_s)
