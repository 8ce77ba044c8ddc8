"""The program worker: runs a program (:class:`~handteach.teach.program.ProgramRunner`) on a
thread of its own, so a replay or a wait for a gesture never blocks the window.

The window hands it the program, the arm and the library; the control worker's held gestures
go straight to :meth:`post_gesture` (any thread); :meth:`stop` (any thread) ends the program at
once and the arm holds. Each step, wait, branch and the end come back as ``event`` signals.
"""

from __future__ import annotations

import threading
from typing import Any

from PySide6 import QtCore

from handteach.teach.program import Program, ProgramRunner


class ProgramWorker(QtCore.QObject):
    event = QtCore.Signal(object)        # ProgramEvent
    finished = QtCore.Signal(object)     # ProgramRun
    request_run = QtCore.Signal(object, object, object)   # Program, Device, DemoLibrary

    def __init__(self) -> None:
        super().__init__()
        self._lock = threading.Lock()
        self._runner: ProgramRunner | None = None
        self._thread = QtCore.QThread()
        self._thread.setObjectName("program-worker")
        self.moveToThread(self._thread)
        self.request_run.connect(self._run)
        self._thread.start()

    @property
    def running(self) -> bool:
        with self._lock:
            return self._runner is not None

    def post_gesture(self, event: Any) -> None:
        """A held gesture from the control thread (ignored when no program runs)."""
        with self._lock:
            runner = self._runner
        if runner is not None:
            runner.post_gesture(event)

    def stop(self) -> None:
        """STOP: the program ends now and the arm holds (safe from any thread, and when idle)."""
        with self._lock:
            runner = self._runner
        if runner is not None:
            runner.stop()

    @QtCore.Slot(object, object, object)
    def _run(self, program: Program, device: Any, library: Any) -> None:
        runner = ProgramRunner(program, device, library, on_event=self.event.emit)
        with self._lock:
            self._runner = runner
        try:
            record = runner.run()
        finally:
            with self._lock:
                self._runner = None
        self.finished.emit(record)

    @QtCore.Slot()
    def _shutdown_in_thread(self) -> None:
        pass

    def shutdown(self, timeout_ms: int = 3000) -> None:
        from handteach.gui.worker_thread import end_worker_thread

        self.stop()
        end_worker_thread(self, self._thread, timeout_ms)
