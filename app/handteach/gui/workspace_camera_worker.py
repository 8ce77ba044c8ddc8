"""The workspace cameras' worker: opens and closes them off the GUI thread.

Opening a camera can take seconds (a webcam's driver, the ROS agent, the simulator camera's
renderer process), so it happens here. Once started, each camera captures on its own thread;
its frames go to the teach machine (kept while recording) and its newest small preview is
read by the window's timer (a few hundred pixels, whatever the camera's resolution).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from PySide6 import QtCore

from handteach.devices.cameras import CameraError, CameraFrame, parse_camera_specs
from handteach.gui.worker_thread import end_worker_thread
from handteach.teach.workspace_cameras import WorkspaceCameras

TeachGetter = Callable[[], Any]     # the teach machine now, or None before the control thread made it


class WorkspaceCameraWorker(QtCore.QObject):
    started = QtCore.Signal(object)       # [camera names]
    failed = QtCore.Signal(str)           # why the cameras could not start
    stopped = QtCore.Signal()
    request_start = QtCore.Signal(object, object, object)   # [specs], device or None, ROS options
    request_stop = QtCore.Signal()

    def __init__(self, teach: TeachGetter) -> None:
        super().__init__()
        self._teach = teach
        self._cameras: WorkspaceCameras | None = None    # read by the GUI thread's preview timer
        self._thread = QtCore.QThread()
        self._thread.setObjectName("workspace-camera-worker")
        self.moveToThread(self._thread)
        self.request_start.connect(self._start)
        self.request_stop.connect(self._stop)
        self._thread.start()

    @property
    def cameras(self) -> WorkspaceCameras | None:
        return self._cameras

    def shutdown(self, timeout_ms: int = 3000) -> None:
        end_worker_thread(self, self._thread, timeout_ms)

    # -- worker thread --------------------------------------------------------------------------
    @QtCore.Slot()
    def _shutdown_in_thread(self) -> None:
        self._stop()

    @QtCore.Slot(object, object, object)
    def _start(self, specs: list[str], device: Any, ros_options: Any) -> None:
        self._stop()
        try:
            parsed = parse_camera_specs(specs)
            cameras = WorkspaceCameras.from_specs(parsed, device=device, ros_options=ros_options or {})
            cameras.start()
        except (ValueError, CameraError) as exc:
            self.failed.emit(str(exc))
            return
        for capture in cameras.captures:
            capture.want_preview = True
            rate = capture.source.rate_hz

            def sink(frame: CameraFrame, rate: float | None = rate) -> None:
                teach = self._teach()
                if teach is not None:
                    teach.on_camera_frame(frame, rate)
            capture.add_sink(sink)
        self._cameras = cameras
        self.started.emit(cameras.names)

    @QtCore.Slot()
    def _stop(self) -> None:
        cameras, self._cameras = self._cameras, None
        if cameras is not None:
            cameras.stop()
            self.stopped.emit()
