"""Fixtures for the GUI tests: a main window on the simulated PX100, checked for leftovers."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

pytest.importorskip("pytestqt")

from PySide6 import QtCore  # noqa: E402

# as the application does: GL views in several windows share their GL resources
QtCore.QCoreApplication.setAttribute(QtCore.Qt.ApplicationAttribute.AA_ShareOpenGLContexts)

from gui_helpers import live_worker_threads, wait_threads_gone  # noqa: E402


@pytest.fixture(autouse=True)
def _garbage_on_the_gui_thread(qapp) -> Iterator[None]:
    """As the application does: cyclic garbage (closed widgets among it) is collected on the GUI
    thread, never by whichever worker thread happens to allocate."""
    import gc

    from handteach.gui.gui_thread_gc import collect_garbage_on_gui_thread

    collect_garbage_on_gui_thread()
    yield
    gc.collect()


@pytest.fixture
def main_window(qtbot) -> Iterator[object]:
    """A connected window (sim PX100), no source running; closed and checked afterwards."""
    from handteach.gui.main_window import MainWindow

    assert not live_worker_threads(), f"threads left by an earlier test: {live_worker_threads()}"
    window = MainWindow(robot="px100", backend="sim", source="demo", connect=True, start_source=False)
    qtbot.addWidget(window)
    window.resize(1400, 860)
    window.show()
    qtbot.waitExposed(window)
    # no window manager under Xvfb: activate by hand (window shortcuts need an active window)
    window.activateWindow()
    qtbot.waitUntil(window.isActiveWindow, timeout=3000)
    qtbot.waitUntil(lambda: window.device_worker.device is not None and window.control_worker.teach is not None
                    and window.control_worker.teach.player is not None, timeout=10000)
    yield window
    window.close()
    from PySide6 import QtWidgets

    assert not [x for x in QtWidgets.QApplication.topLevelWidgets() if x.isVisible()], "a window outlived the test"
    assert not window.device_worker._thread.isRunning()
    assert not window.control_worker._thread.isRunning()
    assert window.tracking_worker is None
    assert wait_threads_gone() == []


