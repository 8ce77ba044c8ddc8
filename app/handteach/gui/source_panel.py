"""Source selection: the demo hand, a webcam by index, a video file, or a VR headset.

For a headset the panel shows the address to open in its browser, as text and as a QR code,
and whether a headset is connected and at what rate.
"""

from __future__ import annotations

from typing import Any

from PySide6 import QtCore, QtGui, QtWidgets

WEBCAM_CHOICES = 4
VR_PORT = 8765
VR_CHOICES = (
    ("VR headset: this machine or a tethered one (http://localhost)", f"vr:{VR_PORT}"),
    ("VR headset on the network (HTTPS, self-signed)", f"vr:{VR_PORT}:lan"),
)


def is_vr_spec(spec: str) -> bool:
    return spec == "vr" or spec.startswith("vr:")


class SourcePanel(QtWidgets.QGroupBox):
    start_requested = QtCore.Signal(str)   # a source spec: demo, webcam:N, or a path
    stop_requested = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Hand source", parent)
        layout = QtWidgets.QGridLayout(self)
        self.combo = QtWidgets.QComboBox()
        self.combo.addItem("Webcam 0, else the demo hand", "auto")
        self.combo.addItem("Demo hand (no camera needed)", "demo")
        for index in range(WEBCAM_CHOICES):
            self.combo.addItem(f"Webcam {index}", f"webcam:{index}")
        self.combo.addItem("Video file…", "video")
        for label, spec in VR_CHOICES:
            self.combo.addItem(label, spec)
        self.path_edit = QtWidgets.QLineEdit()
        self.path_edit.setPlaceholderText("video file")
        self.browse_button = QtWidgets.QPushButton("Browse…")
        self.start_button = QtWidgets.QPushButton("Start tracking")
        self.stop_button = QtWidgets.QPushButton("Stop tracking")
        # what runs now: "auto" names the source it resolved to (a camera, or the demo hand)
        self.active_label = QtWidgets.QLabel("")
        self.active_label.setWordWrap(True)
        self.active_label.setStyleSheet("font-weight: bold;")
        for button in (self.browse_button, self.start_button, self.stop_button):
            button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        layout.addWidget(self.combo, 0, 0, 1, 2)
        layout.addWidget(self.path_edit, 1, 0)
        layout.addWidget(self.browse_button, 1, 1)
        layout.addWidget(self.start_button, 2, 0)
        layout.addWidget(self.stop_button, 2, 1)
        layout.addWidget(self.active_label, 3, 0, 1, 2)
        # the VR headset: where to point its browser, and whether it is there
        self.vr_box = QtWidgets.QWidget()
        vr_layout = QtWidgets.QHBoxLayout(self.vr_box)   # QR code beside the text: the side column is short
        vr_layout.setContentsMargins(0, 0, 0, 0)
        self.vr_qr_label = QtWidgets.QLabel()
        self.vr_qr_label.setAlignment(QtCore.Qt.AlignmentFlag.AlignTop)
        self.vr_url_label = QtWidgets.QLabel("")
        self.vr_url_label.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        self.vr_url_label.setWordWrap(True)
        self.vr_status_label = QtWidgets.QLabel("")
        self.vr_status_label.setWordWrap(True)
        text_column = QtWidgets.QVBoxLayout()
        text_column.addWidget(self.vr_url_label)
        text_column.addWidget(self.vr_status_label)
        text_column.addStretch(1)
        vr_layout.addWidget(self.vr_qr_label)
        vr_layout.addLayout(text_column, 1)
        layout.addWidget(self.vr_box, 4, 0, 1, 2)
        self.vr_connected = False
        self.vr_rate_hz = 0.0
        self.combo.currentIndexChanged.connect(self._update)
        self.browse_button.clicked.connect(self._browse)
        self.start_button.clicked.connect(self._start)
        self.stop_button.clicked.connect(self.stop_requested)
        self.set_running(False)
        self._update()

    def spec(self) -> str:
        kind = str(self.combo.currentData())
        return self.path_edit.text().strip() if kind == "video" else kind

    def set_spec(self, spec: str) -> None:
        index = self.combo.findData(spec)
        if index >= 0:
            self.combo.setCurrentIndex(index)
        elif is_vr_spec(spec):      # a headset on another port
            self.combo.addItem(f"VR headset ({spec})", spec)
            self.combo.setCurrentIndex(self.combo.count() - 1)
        elif spec:
            self.combo.setCurrentIndex(self.combo.findData("video"))
            self.path_edit.setText(spec)
        self._update()

    def set_running(self, running: bool) -> None:
        self.start_button.setEnabled(not running)
        self.stop_button.setEnabled(running)
        self.combo.setEnabled(not running)
        if not running:
            self.active_label.setText("")
            self.vr_connected, self.vr_rate_hz = False, 0.0
            self.vr_url_label.setText("")
            self.vr_qr_label.clear()
            self.vr_qr_label.setMinimumSize(0, 0)
            self.vr_status_label.setText("")
        self._update()

    def show_vr_status(self, status: Any) -> None:
        """A VR source's report (gui.tracking_worker.VrStatus): URL, QR code, connection, rate."""
        self.vr_url_label.setText(f"Open in the headset's browser:\n{status.url}")
        if status.qr_png:
            pixmap = QtGui.QPixmap()
            if pixmap.loadFromData(status.qr_png, "PNG"):
                self.vr_qr_label.setPixmap(pixmap)
                self.vr_qr_label.setMinimumSize(pixmap.size())   # a clipped QR code does not scan
        self.vr_connected, self.vr_rate_hz = status.connected > 0, float(status.rate_hz)
        if self.vr_connected:
            text = f"headset connected, {status.rate_hz:.0f} messages/s"
        else:
            text = "waiting for the headset…"
        if status.invalid:
            text += f" ({status.invalid} refused)"
        self.vr_status_label.setText(text)

    def show_active(self, spec: str, note: str = "") -> None:
        """The source that runs (``auto`` until it has resolved), with the reason where there is one."""
        if spec == "auto":
            text = "running: looking for webcam 0…"
        elif spec == "demo":
            text = "running: the demo hand"
        elif spec.startswith("webcam:"):
            text = f"running: webcam {spec.split(':', 1)[1]}"
        elif is_vr_spec(spec):
            text = "running: VR headset" + (" on the network" if spec.endswith(":lan") else "")
        else:
            text = f"running: {spec.replace(chr(92), '/').rsplit('/', 1)[-1]}"
        self.active_label.setText(f"{text} ({note})" if note else text)

    @property
    def active_text(self) -> str:
        return self.active_label.text()

    def _update(self) -> None:
        video = self.combo.currentData() == "video"
        self.path_edit.setVisible(video)
        self.browse_button.setVisible(video)
        self.vr_box.setVisible(is_vr_spec(str(self.combo.currentData())))

    def _browse(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Choose a video", "",
                                                        "Videos (*.mp4 *.avi *.mov *.mkv *.webm);;All files (*)")
        if path:
            self.path_edit.setText(path)

    def _start(self) -> None:
        spec = self.spec()
        if spec:
            self.start_requested.emit(spec)
