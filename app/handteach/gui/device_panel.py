"""Device panel: backend, robot, scene, connect/disconnect, live status and command latency.

The big STOP lives in the main window's top bar so that it is visible whatever panel is
shown; this panel carries a second one beside the connection controls. The figures are
rows of a :class:`FigureGrid` (``self.figures.add_row``): a long value is elided with its
whole text in the tooltip, and the joints are a table that fits any arm.

The scene row lists the scenes that fit the chosen arm (its default first; see
``handteach.robot.scene.scenes_for_robot``), as the device worker reads them from disk; the
panel remembers a choice per arm and says so with ``scene_chosen``. It applies to the
simulated arm only (a real arm's table is what it is).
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
    scene_chosen = QtCore.Signal(str, str)         # robot, scene: the operator picked another scene
    stop_requested = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Arm", parent)
        layout = QtWidgets.QVBoxLayout(self)
        self._joints_of: dict[str, list[str]] = {}
        self._scenes_of: dict[str, list[tuple[str, str]]] = {}   # robot → [(scene, description)], default first
        self._scene_of: dict[str, str] = {}                      # robot → the scene chosen for it
        self._connecting = False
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
        self.scene_combo = QtWidgets.QComboBox()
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
        self.figures.add_row("Scene", self.scene_combo,
                             "what the simulated arm finds on its table; another one reconnects it there")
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
        self.robot_combo.currentIndexChanged.connect(self._on_robot_changed)
        self.scene_combo.activated.connect(self._on_scene_activated)   # the operator's pick, not ours
        self.disconnect_button.clicked.connect(self.disconnect_requested)
        self.backend_combo.currentIndexChanged.connect(self._enable_ros_fields)
        self.backend_combo.currentIndexChanged.connect(self._enable_scene_choice)
        self.stop_button.clicked.connect(self.stop_requested)
        self.set_connected(False)

    # -- inputs ----------------------------------------------------------------------------
    @property
    def backend(self) -> str:
        return str(self.backend_combo.currentData())

    @property
    def robot(self) -> str:
        return str(self.robot_combo.currentData())

    @property
    def scene(self) -> str | None:
        """The scene chosen for the selected arm; None: none listed yet (the arm's default then)."""
        data = self.scene_combo.currentData()
        return str(data) if data is not None else None

    def select(self, backend: str | None = None, robot: str | None = None) -> None:
        for combo, value in ((self.backend_combo, backend), (self.robot_combo, robot)):
            if value is not None:
                index = combo.findData(value)
                if index >= 0:
                    combo.setCurrentIndex(index)
        self.joint_table.set_joints(self._joints_of.get(self.robot, []))

    def remember_scenes(self, scene_of: dict[str, str]) -> None:
        """The scene each arm was last used in (from the settings): shown when that arm is chosen."""
        self._scene_of.update(scene_of)
        self._fill_scenes()

    def set_scene_catalog(self, catalog: object) -> None:
        """{robot: [(scene, description), ...]} with each arm's default scene first."""
        if isinstance(catalog, dict):
            self._scenes_of = {str(k): [(str(n), str(d)) for n, d in v] for k, v in catalog.items()}
        self._fill_scenes()

    def show_scene(self, robot: str, scene: str) -> None:
        """The scene an arm is (or will be) connected in, shown without a scene_chosen."""
        self._scene_of[robot] = scene
        if robot == self.robot:
            self._fill_scenes()

    def scene_names(self) -> list[str]:
        return [str(self.scene_combo.itemData(i)) for i in range(self.scene_combo.count())]

    def set_connecting(self, connecting: bool) -> None:
        """While an arm connects no other scene can be chosen (it would queue a second connect)."""
        self._connecting = connecting
        if connecting:
            self.message_label.clear()
            self.status_label.setText("connecting…")
            self.connect_button.setEnabled(False)
        elif not self.disconnect_button.isEnabled():
            self.set_connected(False)   # the attempt failed: Connect again
        self._enable_scene_choice()

    def _on_robot_changed(self, _index: int) -> None:
        self.joint_table.set_joints(self._joints_of.get(self.robot, []))
        self._fill_scenes()

    def _fill_scenes(self) -> None:
        scenes = self._scenes_of.get(self.robot, [])
        wanted = self._scene_of.get(self.robot)
        self.scene_combo.blockSignals(True)
        self.scene_combo.clear()
        for i, (name, description) in enumerate(scenes):
            self.scene_combo.addItem(f"{name} (default)" if i == 0 else name, name)
            self.scene_combo.setItemData(i, description, QtCore.Qt.ItemDataRole.ToolTipRole)
        index = self.scene_combo.findData(wanted) if wanted is not None else -1
        self.scene_combo.setCurrentIndex(index if index >= 0 else (0 if scenes else -1))
        self.scene_combo.blockSignals(False)
        self.scene_combo.setToolTip(self.scene_combo.currentText())
        self._enable_scene_choice()

    def _on_scene_activated(self, _index: int) -> None:
        scene = self.scene
        robot = self.robot
        if scene is None or scene == self._scene_of.get(robot, self.default_scene(robot)):
            return
        self._scene_of[robot] = scene
        self.scene_chosen.emit(robot, scene)

    def default_scene(self, robot: str) -> str | None:
        """The arm's own default scene, once the scenes are listed."""
        scenes = self._scenes_of.get(robot, [])
        return scenes[0][0] if scenes else None

    def _enable_scene_choice(self) -> None:
        # the scene is the simulator's: a real arm or none has no scene to choose
        self.scene_combo.setEnabled(self.backend == "sim" and self.scene_combo.count() > 0 and not self._connecting)

    def ros_options(self) -> dict[str, str | None]:
        """make_device options for the ROS backend, from the panel's fields."""
        return {"master_uri": self.ros_master_edit.text().strip() or None,
                "robot_name": self.robot_name_edit.text().strip() or None}

    def _enable_ros_fields(self) -> None:
        ros = self.backend == "ros" and self.backend_combo.isEnabled()
        self.ros_master_edit.setEnabled(ros)
        self.robot_name_edit.setEnabled(ros)

    def _on_connect(self) -> None:
        self.set_connecting(True)
        self.connect_requested.emit(self.backend, self.robot)

    # -- outputs ---------------------------------------------------------------------------
    def set_connected(self, connected: bool, description: str = "") -> None:
        # a reconnect (another scene) passes through "disconnected": it stays "connecting…"
        self.connect_button.setEnabled(not connected and not self._connecting)
        self.disconnect_button.setEnabled(connected)
        self.backend_combo.setEnabled(not connected)
        self.robot_combo.setEnabled(not connected)
        self._enable_ros_fields()
        self._enable_scene_choice()
        self._description = description if connected else ""
        self.status_label.setText(f"connected — {description}" if connected
                                  else "connecting…" if self._connecting else "disconnected")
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
