"""The operator's main window."""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from handteach.core.robot_profile import load_profile
from handteach.gui.robot_view import RobotView
from handteach.gui.workers import DeviceSnapshot, DeviceWorker


class MainWindow(QtWidgets.QMainWindow):
    def __init__(self, robot: str = "px100", backend: str = "sim", connect: bool = True) -> None:
        super().__init__()
        self.setWindowTitle("handteach")
        self.resize(1400, 860)
        self.robot_name = robot
        self.backend = backend
        self.profile = load_profile(robot)
        self.robot_view = RobotView()
        self.robot_view.set_robot(self.profile)
        self.setCentralWidget(self.robot_view)
        self.status_label = QtWidgets.QLabel("not connected")
        self.statusBar().addWidget(self.status_label, 1)
        self.device_worker = DeviceWorker()
        self.device_worker.snapshot.connect(self._on_snapshot)
        self.device_worker.connected_changed.connect(self._on_connected)
        self.device_worker.message.connect(self._on_message)
        self._go_home_on_connect = True
        self._closed = False
        if connect:
            self.connect_device()

    def connect_device(self) -> None:
        from handteach.core.scene import load_scene

        scene = self.profile.default_scene
        self.robot_view.set_scene(load_scene(scene))
        self.device_worker.request_connect.emit(self.backend, self.robot_name, scene)

    @QtCore.Slot(object)
    def _on_snapshot(self, snapshot: DeviceSnapshot) -> None:
        self.robot_view.set_link_poses(snapshot.link_poses)
        self.robot_view.set_object_poses(snapshot.object_poses)

    @QtCore.Slot(bool, str)
    def _on_connected(self, connected: bool, description: str) -> None:
        self.status_label.setText(description if connected else "not connected")
        if connected and self._go_home_on_connect:
            self.device_worker.request_home.emit(2.0)

    @QtCore.Slot(str, str)
    def _on_message(self, level: str, text: str) -> None:
        self.statusBar().showMessage(text, 8000)

    def grab_window(self) -> QtGui.QImage:
        """The whole window, GL panes included (QWidget.grab leaves them black)."""
        image = self.grab().toImage()
        painter = QtGui.QPainter(image)
        for view in self.findChildren(RobotView):
            if view.isVisible():
                top_left = view.mapTo(self, QtCore.QPoint(0, 0))
                frame = view.grab_image()
                painter.drawImage(QtCore.QRect(top_left, view.size()), frame)
        painter.end()
        return image

    def shutdown(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.device_worker.shutdown()

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        self.shutdown()
        super().closeEvent(event)
