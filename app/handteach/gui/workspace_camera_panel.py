"""The workspace camera: which camera sees the arm's workspace, its small preview and its rate.

Its frames are recorded beside the joint states of every demonstration (and exported as the
data set's images); the hand camera above tracks the operator.
"""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

PREVIEW_SIZE_PX = (240, 180)
CHOICES = (
    ("None", ""),
    ("Simulator camera (the scene's)", "sim"),
    ("Webcam 1", "webcam:1"),
    ("Webcam 2", "webcam:2"),
    ("Webcam 0", "webcam:0"),
    ("Video file…", "file"),
    ("ROS image topic…", "ros"),
)


class WorkspaceCameraPanel(QtWidgets.QGroupBox):
    start_requested = QtCore.Signal(str)    # a --workspace-camera spec
    stop_requested = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Workspace camera", parent)
        layout = QtWidgets.QGridLayout(self)
        self.combo = QtWidgets.QComboBox()
        for label, data in CHOICES:
            self.combo.addItem(label, data)
        self.edit = QtWidgets.QLineEdit()
        self.start_button = QtWidgets.QPushButton("Start camera")
        self.stop_button = QtWidgets.QPushButton("Stop camera")
        for button in (self.start_button, self.stop_button):
            button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        self.preview = QtWidgets.QLabel("no workspace camera")
        self.preview.setFixedSize(*PREVIEW_SIZE_PX)
        self.preview.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
        self.preview.setStyleSheet("QLabel { background: #222; color: #bbb; }")
        self.status_label = QtWidgets.QLabel("")
        self.status_label.setWordWrap(True)
        layout.addWidget(self.combo, 0, 0, 1, 2)
        layout.addWidget(self.edit, 1, 0, 1, 2)
        layout.addWidget(self.start_button, 2, 0)
        layout.addWidget(self.stop_button, 2, 1)
        layout.addWidget(self.preview, 3, 0, 1, 2, QtCore.Qt.AlignmentFlag.AlignHCenter)
        layout.addWidget(self.status_label, 4, 0, 1, 2)
        self.combo.currentIndexChanged.connect(self._update)
        self.start_button.clicked.connect(self._start)
        self.stop_button.clicked.connect(self.stop_requested)
        self.running = False
        self.preview.setVisible(False)
        self._update()

    def spec(self) -> str:
        """The chosen camera as a --workspace-camera spec ("" for none)."""
        data = str(self.combo.currentData() or "")
        text = self.edit.text().strip()
        if data == "file":
            return text
        if data == "ros":
            return f"ros:{text}" if text else ""
        if data == "sim":
            return f"sim:{text}" if text else "sim"
        return data

    def set_spec(self, spec: str) -> None:
        kind = "sim" if spec.startswith("sim") else "ros" if spec.startswith("ros:") else (
            spec if spec.startswith("webcam:") or not spec else "file")
        index = self.combo.findData(kind)
        self.combo.setCurrentIndex(max(index, 0))
        if kind == "file":
            self.edit.setText(spec)
        elif kind == "ros":
            self.edit.setText(spec[4:])
        elif kind == "sim":
            self.edit.setText(spec[4:] if spec.startswith("sim:") else "")
        self._update()

    def set_running(self, running: bool, text: str = "") -> None:
        self.running = running
        if not running:
            self.preview.clear()
            self.preview.setText("no workspace camera")
        self.preview.setVisible(running)      # the side column is short: no empty picture
        self.status_label.setText(text)
        self._update()

    def show_preview(self, image_bgr: np.ndarray) -> None:
        """Draw a small BGR image (the capture's preview, a few hundred pixels wide)."""
        rgb = np.ascontiguousarray(image_bgr[:, :, ::-1])
        height, width = rgb.shape[:2]
        image = QtGui.QImage(rgb.data, width, height, 3 * width, QtGui.QImage.Format.Format_RGB888).copy()
        pixmap = QtGui.QPixmap.fromImage(image).scaled(
            self.preview.size(), QtCore.Qt.AspectRatioMode.KeepAspectRatio,
            QtCore.Qt.TransformationMode.FastTransformation)
        self.preview.setPixmap(pixmap)

    def _update(self) -> None:
        data = str(self.combo.currentData() or "")
        self.edit.setVisible(data in ("file", "ros", "sim"))
        self.edit.setPlaceholderText({"file": "a video file", "ros": "/camera/color/image_raw",
                                      "sim": "scene camera (default: the first)"}.get(data, ""))
        self.start_button.setEnabled(not self.running and bool(self.spec()))
        self.stop_button.setEnabled(self.running)

    def _start(self) -> None:
        spec = self.spec()
        if spec:
            self.start_requested.emit(spec)
