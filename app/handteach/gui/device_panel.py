"""Device panel: backend, robot, connect/disconnect, live status and command latency.

The big STOP lives in the main window's top bar so that it is visible whatever panel is
shown; this panel carries a second one beside the connection controls. The figures are
rows of a :class:`FigureGrid` (``self.figures.add_row``): a long value is elided with its
whole text in the tooltip, and the joints are a table that fits any arm.
"""

from __future__ import annotations

import importlib.util
import os
import time

from PySide6 import QtCore, QtWidgets

from handteach.gui.device_worker import DeviceSnapshot
from handteach.gui.figure_grid import FigureGrid, JointTable
from handteach.robot.profile import available_robots, load_profile

FIGURES_HZ = 5.0   # the panel's figures and joint angles are redrawn at most this often
STOP_CSS = ("QPushButton { background: #d32f2f; color: white; font-size: 18pt; font-weight: bold;"
            " border-radius: 8px; padding: 10px 22px; } QPushButton:pressed { background: #8e1b1b; }")


def make_stop_button(text: str = "STOP") -> QtWidgets.QPushButton:
    button = QtWidgets.QPushButton(text)
    button.setStyleSheet(STOP_CSS)
    button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
    button.setToolTip("Halt the arm now (Space or Esc)")
    # never squeezed by a crowded panel: STOP must stay readable
    button.setMinimumHeight(button.sizeHint().height())
    return button


def ros_backend_available() -> bool:
    return importlib.util.find_spec("handteach.devices.ros") is not None


class DevicePanel(QtWidgets.QGroupBox):
    connect_requested = QtCore.Signal(str, str)    # backend, robot
    disconnect_requested = QtCore.Signal()
    stop_requested = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Arm", parent)
        layout = QtWidgets.QVBoxLayout(self)
        self._joints_of: dict[str, list[str]] = {}
        self.backend_combo = QtWidgets.QComboBox()
        self.backend_combo.addItem("Simulated (PyBullet)", "sim")
        self.backend_combo.addItem("No arm (tracking only)", "null")
        self.backend_combo.addItem("ROS (real arm)", "ros")
        if not ros_backend_available():
            item = self.backend_combo.model().item(2)  # type: ignore[attr-defined]
            item.setEnabled(False)
            item.setText("ROS (real arm) — not available in this build")
        self.robot_combo = QtWidgets.QComboBox()
        for name in available_robots():
            try:
                profile = load_profile(name)
                label = profile.display_name
                self._joints_of[name] = list(profile.arm_joints)
            except Exception:  # a broken profile folder is listed but marked
                label = f"{name} (profile error)"
            self.robot_combo.addItem(label, name)
        # ROS: which master, and the arm's namespace there (Interbotix: robot_name)
        self.ros_master_edit = QtWidgets.QLineEdit(os.environ.get("ROS_MASTER_URI", "http://127.0.0.1:11311"))
        self.ros_master_edit.setToolTip("ROS master URI, e.g. http://robot-pc:11311")
        self.robot_name_edit = QtWidgets.QLineEdit()
        self.robot_name_edit.setPlaceholderText("the profile's (px100, panda)")
        self.robot_name_edit.setToolTip("the arm's ROS namespace (Interbotix robot_name)")
        self.connect_button = QtWidgets.QPushButton("Connect")
        self.disconnect_button = QtWidgets.QPushButton("Disconnect")
        self.stop_button = make_stop_button()
        buttons = QtWidgets.QHBoxLayout()
        buttons.addWidget(self.connect_button)
        buttons.addWidget(self.disconnect_button)
        self.message_label = QtWidgets.QLabel("")
        self.message_label.setWordWrap(True)
        self.message_label.setStyleSheet("color: #c62828;")
        self.figures = FigureGrid()
        self.figures.add_row("Backend", self.backend_combo)
        self.figures.add_row("Robot", self.robot_combo)
        self.figures.add_row("ROS master", self.ros_master_edit)
        self.figures.add_row("Robot name", self.robot_name_edit)
        self.status_label = self.figures.add_row("Status", "disconnected")
        self.status_label.setStyleSheet("font-weight: bold;")
        self.latency_label = self.figures.add_row("Command call", "–", "time the arm's command call takes")
        self.capture_label = self.figures.add_row("Frame → arm", "–",
                                                  "from the camera frame's capture to the command sent")
        self.joint_table = JointTable()
        layout.addWidget(self.figures)
        layout.addLayout(buttons)
        joints_title = QtWidgets.QLabel("Joints [rad]")
        layout.addWidget(joints_title)
        layout.addWidget(self.joint_table)
        layout.addWidget(self.message_label)
        layout.addWidget(self.stop_button)
        self._capture_to_command_ms: float | None = None
        self._pending_snapshot: DeviceSnapshot | None = None
        self._figures_shown_s = 0.0
        self._figures_timer = QtCore.QTimer(self)
        self._figures_timer.setSingleShot(True)
        self._figures_timer.timeout.connect(self._show_figures)
        self._description = ""
        self.connect_button.clicked.connect(self._on_connect)
        self.robot_combo.currentIndexChanged.connect(
            lambda _i: self.joint_table.set_joints(self._joints_of.get(self.robot, [])))
        self.disconnect_button.clicked.connect(self.disconnect_requested)
        self.backend_combo.currentIndexChanged.connect(self._enable_ros_fields)
        self.stop_button.clicked.connect(self.stop_requested)
        self.set_connected(False)

    # -- inputs ----------------------------------------------------------------------------
    @property
    def backend(self) -> str:
        return str(self.backend_combo.currentData())

    @property
    def robot(self) -> str:
        return str(self.robot_combo.currentData())

    def select(self, backend: str | None = None, robot: str | None = None) -> None:
        for combo, value in ((self.backend_combo, backend), (self.robot_combo, robot)):
            if value is not None:
                index = combo.findData(value)
                if index >= 0:
                    combo.setCurrentIndex(index)
        self.joint_table.set_joints(self._joints_of.get(self.robot, []))

    def ros_options(self) -> dict[str, str | None]:
        """make_device options for the ROS backend, from the panel's fields."""
        return {"master_uri": self.ros_master_edit.text().strip() or None,
                "robot_name": self.robot_name_edit.text().strip() or None}

    def _enable_ros_fields(self) -> None:
        ros = self.backend == "ros" and self.backend_combo.isEnabled()
        self.ros_master_edit.setEnabled(ros)
        self.robot_name_edit.setEnabled(ros)

    def _on_connect(self) -> None:
        self.message_label.clear()
        self.status_label.setText("connecting…")
        self.connect_button.setEnabled(False)
        self.connect_requested.emit(self.backend, self.robot)

    # -- outputs ---------------------------------------------------------------------------
    def set_connected(self, connected: bool, description: str = "") -> None:
        self.connect_button.setEnabled(not connected)
        self.disconnect_button.setEnabled(connected)
        self.backend_combo.setEnabled(not connected)
        self.robot_combo.setEnabled(not connected)
        self._enable_ros_fields()
        self._description = description if connected else ""
        self.status_label.setText(f"connected — {description}" if connected else "disconnected")
        if not connected:
            self.latency_label.setText("–")
            self.capture_label.setText("–")
            self.joint_table.set_values(None)

    def show_error(self, text: str) -> None:
        self.message_label.setText(text)

    @property
    def error_text(self) -> str:
        return self.message_label.text()

    def show_snapshot(self, snapshot: DeviceSnapshot) -> None:
        """The status at once; the figures and joints at most ``FIGURES_HZ`` times a second
        (nobody reads numbers at 30 Hz, and each new text costs the GUI thread a layout pass)."""
        state = snapshot.state
        status = "error" if state.error else ("moving" if state.moving else "holding")
        # the connection stays in view: which arm, which backend, and what it does now
        # the live state first, then what is connected: one line that fits the panel
        self.status_label.setText(f"{status} — {self._description}" if self._description else status)
        self._pending_snapshot = snapshot
        wait_s = self._figures_shown_s + 1.0 / FIGURES_HZ - time.monotonic()
        if wait_s <= 0.0:
            self._show_figures()
        elif not self._figures_timer.isActive():
            self._figures_timer.start(max(1, int(wait_s * 1000.0)))   # the newest one is shown then

    def _show_figures(self) -> None:
        snapshot, self._pending_snapshot = self._pending_snapshot, None
        if snapshot is None:
            return
        self._figures_shown_s = time.monotonic()
        state = snapshot.state
        latency = snapshot.command_latency_ms
        self.latency_label.setText("–" if latency is None else f"{latency:.1f} ms")
        capture = self._capture_to_command_ms
        self.capture_label.setText("–" if capture is None else f"{capture:.0f} ms")
        if len(self.joint_table.values) != len(state.q_rad):
            names = self._joints_of.get(self.robot, [])
            self.joint_table.set_joints(names if len(names) == len(state.q_rad)
                                        else [f"joint {i + 1}" for i in range(len(state.q_rad))])
        self.joint_table.set_values(state.q_rad)

    def show_capture_latency(self, ms: float | None) -> None:
        """Frame capture → command sent, from the live loop (what the operator feels)."""
        self._capture_to_command_ms = ms
