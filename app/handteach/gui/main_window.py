"""The operator's main window.

Top: mode indicator and the always-visible STOP. Middle: camera preview beside the 3D
robot view. Below: Record/Play/Loop/Stop. Right: source, arm, demonstrations, calibration.
The window owns three workers (device, capture+tracking, control); closing it ends them.
"""

from __future__ import annotations

import html
import time
from pathlib import Path

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from handteach.gui.camera_view import CameraOverlay, CameraView
from handteach.gui.control_worker import ControlStatus, ControlWorker
from handteach.gui.demos_panel import DemosPanel
from handteach.gui.device_panel import DevicePanel, make_stop_button
from handteach.gui.device_worker import DeviceSnapshot, DeviceWorker
from handteach.gui.first_run_guide import FirstRunGuide
from handteach.gui.generation_panel import GenerationPanel
from handteach.gui.help_menu import HelpMenu
from handteach.gui.latency_chart import LatencyChart
from handteach.gui.mode_indicator import IndicatorState, ModeIndicator
from handteach.gui.program_panel import ProgramPanel
from handteach.gui.program_worker import ProgramWorker
from handteach.gui.robot_view import ADAPTED_PATH_RGBA, PATH_RGBA, RobotView
from handteach.gui.settings import GuiSettings, load_settings, save_settings
from handteach.gui.source_panel import SourcePanel
from handteach.gui.teach_controls import TeachControls
from handteach.gui.tracking_worker import DemoActMaker, TrackedFrame, TrackingWorker, demo_act_for_arm
from handteach.gui.workspace_camera_panel import WorkspaceCameraPanel
from handteach.gui.workspace_camera_worker import WorkspaceCameraWorker
from handteach.hand.features import compute_features


def _swatch(rgba: tuple[float, ...]) -> str:
    """A short thick line in a path's colour, for the legend under the 3D view."""
    r, g, b = (int(round(255 * c)) for c in rgba[:3])
    return f"<span style='color:#{r:02x}{g:02x}{b:02x}; font-weight:bold'>━━</span>"


GHOST_HIDE_RAD = 0.08   # closer than this to the commanded target, the arm hides its ghost
TEACH_LABELS = {"idle": "Idle", "recording": "Recording", "playing": "Playing"}
HOME_MOVE_S = 2.0       # a newly connected arm goes to its home pose in this time
# the demo hand's fist before its fingers come up while a new arm homes: the act starts from home
DEMO_LEAD_IN_S = HOME_MOVE_S + 0.5


class MainWindow(QtWidgets.QMainWindow):
    def __init__(self, robot: str | None = None, backend: str | None = None, source: str | None = None,
                 connect: bool = True, start_source: bool = False, settings: GuiSettings | None = None,
                 remember: bool = True, ros_master: str | None = None, ros_robot_name: str | None = None,
                 workspace_cameras: list[str] | None = None) -> None:
        super().__init__()
        self.setWindowTitle("handteach — teach by demonstration")
        self.settings = settings or load_settings()
        self._remember = remember      # False: a benchmark or test window leaves the settings alone
        self.loop_videos = False       # True: a video file starts again at its end (benchmarks, demos)
        self.robot_name = robot or self.settings.robot
        self.backend = backend or self.settings.backend
        self.source_spec = source or self.settings.source
        self.active_source_spec = self.source_spec
        self._closed = False
        self._stopped_at: float | None = None
        self._teach_state = "Idle"
        self._teach_phase: str | None = None
        self._teach_grasp_mode: str | None = None
        self._steps = 0
        self._loop = False
        self._can_play = False
        self._fps = 0.0
        self._control = ControlStatus(False, False, self.settings.mapping)
        self._device_status = "disconnected"
        self._last_frame_s = 0.0
        self._q_rad: np.ndarray | None = None
        self._stopping_trackers: list[TrackingWorker] = []   # stopped, joined at close
        self._device_hint = ""
        # connect (backend, robot, scene or None) or disconnect (None)
        self._after_detach: list[tuple[str, str, str | None] | None] = []
        self._banner_source = False    # the banner shows a source error (a working source clears it)
        self._rehearsal_ghost = False  # the ghost shows a rehearsal in simulation, not the live target
        self.rehearsal_ghost_frames = 0   # rehearsal poses drawn (a figure for tests and benchmarks)
        self._demo_act: DemoActMaker | None = None   # the demo hand's act for the arm (None: Seed B's)

        # -- widgets -------------------------------------------------------------------------
        self.mode_indicator = ModeIndicator()
        self.stop_button = make_stop_button("■ STOP")
        self.stop_button.setMinimumHeight(74)
        self.camera_view = CameraView()
        self.robot_view = RobotView()
        self.reset_view_button = QtWidgets.QPushButton("Reset view")
        self.reset_view_button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        self.teach_controls = TeachControls()
        self.source_panel = SourcePanel()
        self.source_panel.set_spec(self.source_spec)
        self.device_panel = DevicePanel()
        self.device_panel.select(self.backend, self.robot_name)
        self.device_panel.remember_scenes(self.settings.scenes)
        if ros_master:
            self.device_panel.ros_master_edit.setText(ros_master)
        if ros_robot_name:
            self.device_panel.robot_name_edit.setText(ros_robot_name)
        self.workspace_camera_panel = WorkspaceCameraPanel()
        # cameras asked for at start (--workspace-camera): started once the arm is there (sim: its scene)
        self._pending_workspace_cameras = list(workspace_cameras or [])
        if self._pending_workspace_cameras:
            self.workspace_camera_panel.set_spec(self._pending_workspace_cameras[0])
        self._workspace_preview_seq = -1
        self._workspace_rate = (0.0, 0)         # (time, frames) of the last rate reading
        self.demos_panel = DemosPanel()
        self.program_panel = ProgramPanel()
        self.generation_panel = GenerationPanel(self._library_folder)
        # the demo hand's gestures for programs, one each time a program starts waiting (tests, demos)
        self.demo_gestures: list[str] = []
        self.calibrate_button = QtWidgets.QPushButton("Calibrate camera → workspace…")
        self.calibrate_button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        self.calibration_label = QtWidgets.QLabel(self._calibration_text())
        self.mapping_combo = QtWidgets.QComboBox()
        self.mapping_combo.addItem("Joint (Seed B gestures)", "joint")
        self.mapping_combo.addItem("Cartesian (retargeting QP)", "cartesian")
        self.mapping_combo.setCurrentIndex(max(self.mapping_combo.findData(self.settings.mapping), 0))
        self.wizard: QtWidgets.QWizard | None = None
        self._meshes: dict[str, object] = {}
        self.calibration_label.setWordWrap(True)
        self.banner = QtWidgets.QLabel("")
        self.banner.setWordWrap(True)
        self.banner.setStyleSheet("QLabel { background: #fdecea; color: #8e1b1b; padding: 6px;"
                                  " border: 1px solid #e0a0a0; border-radius: 4px; font-weight: bold; }")
        self.banner.hide()

        top = QtWidgets.QHBoxLayout()
        top.addWidget(self.mode_indicator, 1)
        self.latency_chart = LatencyChart()
        top.addWidget(self.latency_chart)
        top.addWidget(self.stop_button)
        robot_pane = QtWidgets.QWidget()
        robot_layout = QtWidgets.QVBoxLayout(robot_pane)
        robot_layout.setContentsMargins(0, 0, 0, 0)
        robot_layout.addWidget(self.robot_view, 1)
        robot_bar = QtWidgets.QHBoxLayout()
        # how P plays the selection now: adapted (its path in green beside the recorded one), as recorded, refused
        self.path_legend = QtWidgets.QLabel("")
        self.path_legend.setWordWrap(True)
        self.path_legend.setTextFormat(QtCore.Qt.TextFormat.RichText)
        robot_bar.addWidget(self.path_legend, 1)
        robot_bar.addWidget(self.reset_view_button)
        robot_layout.addLayout(robot_bar)
        self.splitter = QtWidgets.QSplitter(QtCore.Qt.Orientation.Horizontal)
        self.splitter.addWidget(self.camera_view)
        self.splitter.addWidget(robot_pane)
        self.splitter.setSizes([560, 560])
        centre = QtWidgets.QVBoxLayout()
        centre.addLayout(top)
        centre.addWidget(self.banner)
        centre.addWidget(self.splitter, 1)
        centre.addWidget(self.teach_controls)
        side = QtWidgets.QVBoxLayout()
        side.addWidget(self.source_panel)
        side.addWidget(self.workspace_camera_panel)
        side.addWidget(self.device_panel)
        calibration_box = QtWidgets.QGroupBox("Mapping and calibration")
        calibration_layout = QtWidgets.QVBoxLayout(calibration_box)
        mapping_row = QtWidgets.QHBoxLayout()
        mapping_row.addWidget(QtWidgets.QLabel("Mapping"))
        mapping_row.addWidget(self.mapping_combo, 1)
        calibration_layout.addLayout(mapping_row)
        calibration_layout.addWidget(self.calibration_label)
        calibration_layout.addWidget(self.calibrate_button)
        side.addWidget(calibration_box)
        side.addWidget(self.demos_panel, 1)
        side.addWidget(self.program_panel, 1)
        side.addWidget(self.generation_panel)
        side_widget = QtWidgets.QWidget()
        side_widget.setLayout(side)
        side_widget.setFixedWidth(360)   # the panels wrap and elide inside this; they never widen it
        # a short window scrolls the side panels instead of squashing their rows together
        self.side_scroll = QtWidgets.QScrollArea()
        self.side_scroll.setWidget(side_widget)
        self.side_scroll.setWidgetResizable(True)
        self.side_scroll.setFrameShape(QtWidgets.QFrame.Shape.NoFrame)
        self.side_scroll.setHorizontalScrollBarPolicy(QtCore.Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.side_scroll.setFixedWidth(360 + self.side_scroll.verticalScrollBar().sizeHint().width())
        body = QtWidgets.QHBoxLayout()
        body.addLayout(centre, 1)
        body.addWidget(self.side_scroll)
        central = QtWidgets.QWidget()
        central.setLayout(body)
        self.setCentralWidget(central)
        self.status_label = QtWidgets.QLabel("")
        self.statusBar().addPermanentWidget(self.status_label)
        # the first run: a guide over the camera pane until the first recording
        self.guide = FirstRunGuide(self.camera_view)
        self.guide.set_demo(self.source_spec in ("demo", "auto"))
        self.guide.setVisible(not self.settings.guide_done)
        self.help_menu = HelpMenu(self, self.menuBar())
        self.help_menu.guide_toggled.connect(self.show_guide)
        if self.settings.geometry is not None:
            self.restoreGeometry(self.settings.geometry)
        else:
            screen = QtGui.QGuiApplication.primaryScreen()
            room = screen.availableGeometry().size() if screen is not None else QtCore.QSize(1500, 900)
            self.resize(min(1500, room.width()), min(900, room.height()))   # never larger than the screen

        # -- workers -------------------------------------------------------------------------
        self.device_worker = DeviceWorker()
        self.control_worker = ControlWorker(robot=self.robot_name, mapping=self.settings.mapping)
        self.program_worker = ProgramWorker()
        self.tracking_worker: TrackingWorker | None = None
        self.workspace_camera_worker = WorkspaceCameraWorker(lambda: self.control_worker.live_session.teach)
        self.workspace_camera_worker.started.connect(self._on_workspace_camera_started)
        self.workspace_camera_worker.failed.connect(self._on_workspace_camera_failed)
        self.workspace_camera_worker.stopped.connect(lambda: self.workspace_camera_panel.set_running(False))
        self.workspace_camera_panel.start_requested.connect(lambda spec: self.start_workspace_cameras([spec]))
        self.workspace_camera_panel.stop_requested.connect(self.workspace_camera_worker.request_stop)
        # the preview and rate: a small image a few times a second (the capture makes it, not this thread)
        self._workspace_timer = QtCore.QTimer(self)
        self._workspace_timer.setInterval(100)
        self._workspace_timer.timeout.connect(self._show_workspace_camera)

        self.device_worker.robot_ready.connect(self._on_robot_ready)
        self.device_worker.snapshot.connect(self._on_device_snapshot)
        self.device_worker.connected_changed.connect(self._on_connected)
        self.device_worker.message.connect(self._on_device_message)
        self.device_worker.connect_finished.connect(self._on_connect_finished)
        self.device_worker.scenes_listed.connect(self._on_scenes_listed)
        self.device_worker.request_scenes.emit()
        self.control_worker.teach_changed.connect(self._on_teach)
        self.control_worker.demos_listed.connect(self.demos_panel.set_entries)
        self.control_worker.demos_listed.connect(
            lambda entries, _select: self.program_panel.set_demo_names([e.name for e in entries if not e.error]))
        # held gestures go from the control thread straight to a running program (thread-safe)
        self.control_worker.gesture_fired.connect(self.program_worker.post_gesture,
                                                  QtCore.Qt.ConnectionType.DirectConnection)
        self.program_worker.event.connect(self._on_program_event)
        self.program_worker.finished.connect(self._on_program_finished)
        self.program_panel.run_requested.connect(self.run_program)
        self.program_panel.stop_requested.connect(self.stop)
        self.control_worker.path_ready.connect(self.robot_view.set_path)
        self.control_worker.figures_ready.connect(self.demos_panel.set_figures)
        self.control_worker.status_changed.connect(self._on_control_status)
        self.control_worker.message.connect(self._on_control_message)
        self.control_worker.calibration_changed.connect(self._on_calibration_changed)
        self.control_worker.mapping_changed.connect(self._on_worker_mapping)
        self.control_worker.device_detached.connect(self._on_device_detached)
        self.control_worker.live_ready.connect(self._on_live_ready)
        self.mapping_combo.currentIndexChanged.connect(self._on_mapping_chosen)
        if self.settings.calibration:
            self.control_worker.request_calibration.emit(self.settings.calibration)

        self.teach_controls.record_requested.connect(lambda: self.press_key("r"))
        self.teach_controls.play_requested.connect(lambda: self.press_key("p"))
        self.teach_controls.loop_toggled.connect(lambda _on: self.press_key("l"))
        self.teach_controls.stop_requested.connect(self.stop)
        self.teach_controls.install_shortcuts(self)
        self.stop_button.clicked.connect(self.stop)
        self.device_panel.stop_requested.connect(self.stop)
        self.demos_panel.stop_requested.connect(self.stop)
        self.device_panel.connect_requested.connect(self.connect_device)
        self.device_panel.disconnect_requested.connect(self.disconnect_device)
        self.device_panel.scene_chosen.connect(self._on_scene_chosen)
        self.source_panel.start_requested.connect(self.start_source)
        self.source_panel.stop_requested.connect(self.stop_source)
        self.demos_panel.selected.connect(self.control_worker.request_select)
        self.demos_panel.selected.connect(self.generation_panel.set_source)
        self.demos_panel.rename_requested.connect(self.control_worker.request_rename)
        self.demos_panel.delete_requested.connect(self.control_worker.request_delete)
        self.demos_panel.refresh_requested.connect(self.control_worker.request_refresh)
        review = self.demos_panel.review
        review.review_requested.connect(self.control_worker.request_review)
        review.delete_last_requested.connect(self.control_worker.request_delete_last)
        review.cursor_moved.connect(self.control_worker.request_preview)
        review.speed_changed.connect(self.control_worker.request_speed)
        review.set_replay_choices(self.settings.replay_as_recorded, self.settings.replay_timing)
        review.as_recorded_changed.connect(self._on_as_recorded_chosen)
        review.timing_changed.connect(self._on_timing_chosen)
        self.control_worker.request_adapt.emit(not self.settings.replay_as_recorded)
        self.control_worker.request_timing.emit(self.settings.replay_timing)
        self.control_worker.adapted_path_ready.connect(self._on_adapted_path)
        self.control_worker.episode_loaded.connect(review.show_episode)
        self.control_worker.preview_ready.connect(self.robot_view.set_ghost_poses)
        self.control_worker.rehearsal_ghost.connect(self._on_rehearsal_ghost)
        self.control_worker.latency_sample.connect(self.latency_chart.add_sample)
        self.control_worker.preflight_marker.connect(self.robot_view.set_marker)
        self.reset_view_button.clicked.connect(self.robot_view.reset_view)
        self.calibrate_button.clicked.connect(self.open_calibration)

        self._indicator_timer = QtCore.QTimer(self)
        self._indicator_timer.setInterval(100)
        self._indicator_timer.timeout.connect(self._refresh_indicator)
        self._indicator_timer.start()

        if connect:
            self.connect_device(self.backend, self.robot_name)
        else:
            self.device_worker.request_robot_view.emit(self.robot_name, self.settings.scenes.get(self.robot_name))
        if start_source:
            self.start_source(self.source_spec)

    # -- device --------------------------------------------------------------------------
    @QtCore.Slot(str, str)
    def connect_device(self, backend: str, robot: str) -> None:
        """Connect the arm, the simulated one in the scene chosen for it (its default if none)."""
        self.backend, self.robot_name = backend, robot
        self.device_panel.select(backend, robot)
        self.device_panel.set_connecting(True)
        self.device_worker.set_ros_options(self.device_panel.ros_options())
        self._device_status = "connecting"
        self._device_hint = ""
        scene = self.settings.scenes.get(robot)
        if self.device_worker.device is not None:
            # connecting replaces the device: the control loop lets go of the old one first
            self._detach_then((backend, robot, scene))
        else:
            self.device_worker.request_connect.emit(backend, robot, scene)

    @QtCore.Slot(bool)
    def _on_connect_finished(self, connected: bool) -> None:
        self.device_panel.set_connecting(False)
        if connected and self._pending_workspace_cameras:
            specs, self._pending_workspace_cameras = self._pending_workspace_cameras, []
            self.start_workspace_cameras(specs)

    # -- the workspace camera ----------------------------------------------------------------------
    def start_workspace_cameras(self, specs: list[str]) -> None:
        """Start these cameras on their worker (a simulator camera renders the connected sim arm)."""
        self.workspace_camera_panel.set_running(False, "starting…")
        master = self.device_panel.ros_master_edit.text().strip() or None
        self.workspace_camera_worker.request_start.emit(list(specs), self.device_worker.device,
                                                        {"master_uri": master})

    @QtCore.Slot(object)
    def _on_workspace_camera_started(self, names: list[str]) -> None:
        self._workspace_preview_seq = -1
        self._workspace_rate = (time.monotonic(), 0)
        self.workspace_camera_panel.set_running(True, f"{', '.join(str(n) for n in names)}: starting…")
        self._workspace_timer.start()

    @QtCore.Slot(str)
    def _on_workspace_camera_failed(self, message: str) -> None:
        self._workspace_timer.stop()
        self.workspace_camera_panel.set_running(False, message)
        self._on_control_message("error", message)

    def _show_workspace_camera(self) -> None:
        cameras = self.workspace_camera_worker.cameras
        if cameras is None or not cameras.captures:
            self._workspace_timer.stop()
            return
        capture = cameras.captures[0]
        latest = capture.latest
        if latest is not None and latest.seq != self._workspace_preview_seq:
            preview = capture.preview()
            if preview is not None:
                self.workspace_camera_panel.show_preview(preview)
                self._workspace_preview_seq = latest.seq
        now, frames = time.monotonic(), capture.stats.captured
        then, before = self._workspace_rate
        if now - then >= 1.0:
            rate = (frames - before) / (now - then)
            self._workspace_rate = (now, frames)
            size = f"{latest.width_px}×{latest.height_px}, " if latest is not None else ""
            gaps = len(capture.stats.gaps)
            text = f"{capture.name} ({capture.source.label}): {size}{rate:.0f} fps" + (
                f", {gaps} gap(s)" if gaps else "")
            if capture.stats.error:
                text = f"{capture.name} stopped: {capture.stats.error}"
            elif capture.stats.ended:
                text = f"{capture.name}: the video ended"
            self.workspace_camera_panel.status_label.setText(text)

    @QtCore.Slot(object)
    def _on_scenes_listed(self, catalog: object) -> None:
        """The scenes each arm may work in (read by the device worker)."""
        self.device_panel.set_scene_catalog(catalog)
        if isinstance(catalog, dict):
            # a remembered scene that is gone, or no longer fits its arm, is forgotten
            for robot, scene in list(self.settings.scenes.items()):
                if robot in catalog and scene not in [name for name, _ in catalog[robot]]:
                    del self.settings.scenes[robot]

    @QtCore.Slot(str, str)
    def _on_scene_chosen(self, robot: str, scene: str) -> None:
        """The operator chose another scene: remembered for the arm, and the simulated arm
        reconnects in it at once (the next Connect uses it otherwise)."""
        default = self.device_panel.default_scene(robot)
        if self._teach_state != "Idle":
            # a reconnect would end the recording or replay under way
            self.device_panel.show_scene(robot, self.settings.scenes.get(robot) or default or scene)
            self.statusBar().showMessage("finish the recording or replay before choosing another scene", 10000)
            return
        if scene == default:
            self.settings.scenes.pop(robot, None)   # the default follows the arm's profile
        else:
            self.settings.scenes[robot] = scene
        if self.backend == "sim" and robot == self.robot_name and self.device_worker.device is not None:
            self.connect_device(self.backend, robot)

    @QtCore.Slot()
    def disconnect_device(self) -> None:
        self._detach_then(None)

    def _detach_then(self, action: tuple[str, str, str | None] | None) -> None:
        """The control worker lets go of the device (it says so), then the device worker acts:
        no live command or playback step can reach a device that is being disconnected."""
        self._after_detach.append(action)
        self.control_worker.request_device.emit(None)

    @QtCore.Slot()
    def _on_device_detached(self) -> None:
        if not self._after_detach:
            return   # a detach of the worker's own (the device went away)
        action = self._after_detach.pop(0)
        if action is None:
            self.device_worker.request_disconnect.emit()
        else:
            self.device_worker.request_connect.emit(*action)

    @QtCore.Slot(object, object, object)
    def _on_robot_ready(self, profile: object, meshes: object, scene: object) -> None:
        self._meshes[getattr(profile, "name", "")] = meshes
        self.robot_view.set_robot(profile, meshes)  # type: ignore[arg-type]
        self.robot_view.set_scene(scene)  # type: ignore[arg-type]

    @QtCore.Slot(bool, str)
    def _on_connected(self, connected: bool, description: str) -> None:
        self.device_panel.set_connected(connected, description)
        if connected:
            self._device_status = "connected"
            if not self._banner_source:
                self._show_banner(None)
            device = self.device_worker.device
            self.control_worker.request_device.emit(device)
            self.device_worker.request_home.emit(HOME_MOVE_S)
        else:
            if self._device_status != "error":
                self._device_status = "disconnected"
            self.control_worker.request_device.emit(None)
            self.robot_view.set_ghost_poses(None)
        self._refresh_indicator()

    @QtCore.Slot(object)
    def _on_device_snapshot(self, snapshot: DeviceSnapshot) -> None:
        self.robot_view.set_link_poses(snapshot.link_poses)
        self.robot_view.set_object_poses(snapshot.object_poses)
        self.device_panel.show_snapshot(snapshot)
        self._q_rad = snapshot.state.q_rad
        if snapshot.state.moving:
            self._stopped_at = None
            self._device_status = "moving"
        elif self._stopped_at is not None:
            self._device_status = "stopped"
        else:
            self._device_status = "connected"

    @QtCore.Slot(str, str)
    def _on_device_message(self, level: str, text: str) -> None:
        if level == "error":
            self._device_status = "error"
            # losses an operator fixes elsewhere (a master, a driver to start again): said on the ARM tile
            self._device_hint = ("ROS master lost" if "lost the ROS master" in text
                                 else "no ROS master" if "no ROS master" in text
                                 else "arm driver lost" if "lost the arm's driver" in text else "")
            self.device_panel.show_error(text)
            self._show_banner(text)
        self.statusBar().showMessage(text, 10000)
        self._refresh_indicator()

    # -- source --------------------------------------------------------------------------
    @QtCore.Slot(str)
    def start_source(self, spec: str) -> None:
        self.stop_source()
        self.source_spec = spec
        self.active_source_spec = spec     # what "auto" resolved to, once it has
        self.source_panel.set_spec(spec)
        self.source_panel.set_running(True)
        self.source_panel.show_active(spec)
        self.camera_view.set_message(f"opening {spec}…")
        view = self.camera_view
        worker = TrackingWorker(spec, sink=self.control_worker.submit_observation, loop_video=self.loop_videos,
                                fit_size=lambda: view.image_fit_size_px, demo_act=self._demo_act)
        worker.frame_ready.connect(self._on_frame)
        worker.error.connect(self._on_source_error)
        worker.ended.connect(self._on_source_ended)
        worker.resolved.connect(self._on_source_resolved)
        worker.vr_status.connect(self._on_vr_status)
        worker.opened.connect(self._on_source_opened)
        worker.demo_act_began.connect(self._on_demo_act_began)
        self.control_worker.request_source_name.emit(spec)
        self.tracking_worker = worker
        worker.start()

    @QtCore.Slot()
    def stop_source(self) -> None:
        worker, self.tracking_worker = self.tracking_worker, None
        if worker is not None:
            # asynchronous: a camera that is slow to let go never stalls the window; from now
            # on the old worker feeds nothing, and close joins it
            worker.stop()
            self._stopping_trackers = [t for t in self._stopping_trackers if t.running] + [worker]
            self.control_worker.submit_observation(None, time.monotonic())
            self.camera_view.set_message("tracking stopped")
        self.source_panel.set_running(False)
        self._fps = 0.0

    @QtCore.Slot(object)
    def _on_frame(self, frame: TrackedFrame) -> None:
        if self.tracking_worker is None or self.sender() is not self.tracking_worker:
            return  # a late frame of a source that was just stopped
        self._fps = frame.fps
        self._last_frame_s = time.monotonic()
        if self._banner_source:
            self._show_banner(None)   # the new source works: the old source's error is history
        self.camera_view.set_frame(frame.image, frame.observation)  # type: ignore[arg-type]
        if self.guide.isVisible():
            observation = frame.observation
            features = compute_features(observation) if observation is not None and observation.is_valid() else None
            self.guide.show_hand(features, recording=self._teach_state == "Recording")
        self._update_overlay()

    @QtCore.Slot(str)
    def _on_source_error(self, text: str) -> None:
        if self.tracking_worker is None or self.sender() is not self.tracking_worker:
            return   # a source that was already replaced: its error is not the running one's
        self.stop_source()
        self._show_banner(f"hand source: {text}", source=True)
        self.camera_view.set_message(f"{text}\n\nChoose another source on the right, or the demo hand.")

    @QtCore.Slot(str, str)
    def _on_source_resolved(self, spec: str, note: str) -> None:
        """'auto' picked a camera or the demo hand: say which, and record the real source."""
        if self.sender() is not self.tracking_worker:
            return
        self.active_source_spec = spec
        self.control_worker.request_source_name.emit(spec)
        # the default source stood in for a missing camera: the panel says so while it runs
        self.source_panel.show_active(spec, "no camera found" if spec == "demo" else "")
        self.statusBar().showMessage(note, 15000)

    @QtCore.Slot(object)
    def _on_source_opened(self, rate_hz: object) -> None:
        """The running source's promised frame rate: recordings state it as their nominal rate."""
        if self.sender() is self.tracking_worker:
            self.control_worker.request_source_rate.emit(float(rate_hz) if isinstance(rate_hz, float) else 0.0)

    @QtCore.Slot()
    def _on_demo_act_began(self) -> None:
        """The demo hand begins its pick-and-place again: on a simulator the parts go back where they
        were placed, so that every run (and any recording taken from it) picks the cube where the act
        reaches for it, not thin air where the last run left it. Never during a replay or a program."""
        device = self.device_worker.device
        if self.sender() is not self.tracking_worker or device is None or not device.simulated \
                or self._teach_state == "Playing" or self.program_worker.running:
            return
        self.device_worker.request_set_out_parts.emit()

    @QtCore.Slot(object)
    def _on_vr_status(self, status: object) -> None:
        if self.tracking_worker is not None and self.sender() is self.tracking_worker:
            self.source_panel.show_vr_status(status)
            if not getattr(status, "connected", 0):
                self.camera_view.set_message(f"waiting for the VR headset:\nopen {getattr(status, 'url', '')}")

    @QtCore.Slot(str)
    def _on_source_ended(self, text: str) -> None:
        if self.tracking_worker is None or self.sender() is not self.tracking_worker:
            return
        self.stop_source()
        self.camera_view.set_message(text)

    # -- teaching --------------------------------------------------------------------------
    def press_key(self, key: str) -> None:
        self.control_worker.request_key.emit(key)

    @QtCore.Slot()
    def stop(self) -> None:
        """STOP: the arm holds now, whatever the control thread is doing."""
        self._stopped_at = time.monotonic()
        self.program_worker.stop()        # a program ends at once (its replay, its wait)
        self.device_worker.stop_now()
        self.control_worker.request_key.emit("stop")

    # -- programs --------------------------------------------------------------------------------
    @QtCore.Slot(str)
    def run_program(self, text: str) -> bool:
        """Check the program against the library and run it on the connected arm, live control off
        until it ends. False (and the reason in the panel) when it cannot start."""
        from handteach.teach.program import ProgramProblem, parse_program
        from handteach.teach.store import DemoLibrary

        device = self.device_worker.device
        if self.program_worker.running:
            return False
        if device is None or not device.connected:
            self.program_panel.show_problems([ProgramProblem(0, "no arm is connected")])
            return False
        library = DemoLibrary(self.control_worker._library_dir)
        path = self.program_panel.path
        program, problems = parse_program(text, library.names(), name=path.stem if path else "program", path=path)
        if program is None:
            self.program_panel.show_problems(problems)
            return False
        self.control_worker.request_live_enabled.emit(False)   # the hand's gestures steer no arm now
        self.program_panel.set_running(True)
        self.program_worker.request_run.emit(program, device, library)
        return True

    @QtCore.Slot(object)
    def _on_program_event(self, event: object) -> None:
        self.program_panel.on_event(event)  # type: ignore[arg-type]
        if getattr(event, "kind", "") == "waiting" and self.demo_gestures and self.tracking_worker is not None:
            from handteach.tracking.gesture_act import show_gesture_act

            label = self.demo_gestures.pop(0)
            self.tracking_worker.set_demo_act(lambda size: show_gesture_act(label, size))

    @QtCore.Slot(object)
    def _on_program_finished(self, record: object) -> None:
        self.program_panel.on_finished(record)  # type: ignore[arg-type]
        self.control_worker.request_live_enabled.emit(True)    # armed once the hand re-takes the pose

    @QtCore.Slot(object)
    def _on_teach(self, snapshot: object) -> None:
        state = getattr(snapshot, "state", None)
        self._teach_state = TEACH_LABELS.get(getattr(state, "value", "idle"), "Idle")
        if self._teach_state == "Recording" and not self.settings.guide_done:
            self.settings.guide_done = True   # the first recording: the guide has done its job
            self.show_guide(False)
        self._teach_phase = getattr(snapshot, "phase", None)
        self._teach_grasp_mode = getattr(snapshot, "grasp_mode", None)   # replayed from the recording
        self._steps = int(getattr(snapshot, "steps_recorded", 0))
        self._loop = bool(getattr(snapshot, "loop", False))
        self._can_play = getattr(snapshot, "selected", None) is not None and self._steps > 0
        self.teach_controls.set_state(self._teach_state, self._can_play, self._loop)
        message = str(getattr(snapshot, "message", ""))
        if message:
            self.statusBar().showMessage(message, 10000)
        self._update_overlay()
        self._refresh_indicator()

    @QtCore.Slot()
    def _on_live_ready(self) -> None:
        # A new arm's live loop waits for the activation pose to be taken afresh, and frames
        # that came while it was set up (seconds, on a slow machine) were never seen: the demo
        # hand takes the pose afresh by beginning its act (this arm's) again, from its lead-in
        # fist. The window homes a new arm: its act starts there.
        device = self.device_worker.device
        self._choose_demo_act(self.control_worker.mapping_name, device.profile.home_rad if device is not None else None)

    def _choose_demo_act(self, mapping_name: str, q_start_rad: np.ndarray | None = None) -> None:
        """The demo hand acts out the pick-and-place of the arm through this mapping, from the arm
        standing at ``q_start_rad`` (None: where it stands now), beginning with its lead-in."""
        device = self.device_worker.device
        q_start = q_start_rad if q_start_rad is not None else self._q_rad
        if device is not None and (q_start is None or len(q_start) != device.profile.dof):
            q_start = device.profile.home_rad   # no snapshot of this arm yet
        self._demo_act = None if device is None or q_start is None else demo_act_for_arm(
            device, mapping_name, self.control_worker.workspace, q_start, DEMO_LEAD_IN_S)
        if self.tracking_worker is not None:
            self.tracking_worker.set_demo_act(self._demo_act)

    @property
    def arm_following(self) -> bool:
        """Whether the tracked hand drives the arm now (the activation pose is held)."""
        return self._control.control_active

    @QtCore.Slot(object)
    def _on_control_status(self, status: ControlStatus) -> None:
        self._control = status
        self.device_panel.show_capture_latency(status.capture_to_command_ms)
        ghost = status.ghost_link_poses
        if ghost is not None and status.ghost_q_rad is not None and self._q_rad is not None \
                and len(self._q_rad) == len(status.ghost_q_rad) \
                and float(np.max(np.abs(self._q_rad - status.ghost_q_rad))) < GHOST_HIDE_RAD:
            ghost = None   # the arm is on its target: a ghost inside it would only flicker
        if not self._rehearsal_ghost:   # a rehearsal's ghost is not the live target's to hide
            self.robot_view.set_ghost_poses(ghost)
        if status.grasp_center_m is not None:
            T = np.eye(4)
            T[:3, 3] = status.grasp_center_m
            self.robot_view.set_grasp(T)
        else:
            self.robot_view.set_grasp(None)
        self._update_overlay()

    @QtCore.Slot(bool)
    def _on_as_recorded_chosen(self, as_recorded: bool) -> None:
        self.settings.replay_as_recorded = as_recorded
        self.control_worker.request_adapt.emit(not as_recorded)

    @QtCore.Slot(str)
    def _on_timing_chosen(self, timing: str) -> None:
        self.settings.replay_timing = timing
        self.control_worker.request_timing.emit(timing)

    @QtCore.Slot(object, str)
    def _on_adapted_path(self, points_m: object, how: str) -> None:
        """The path P takes adapted to the objects now (drawn beside the recorded one), and how P plays."""
        self.robot_view.set_adapted_path(points_m)  # type: ignore[arg-type]
        if not how:
            self.path_legend.setText("")
            return
        recorded = _swatch(PATH_RGBA) + " recorded path"
        adapted = f"&nbsp;&nbsp;{_swatch(ADAPTED_PATH_RGBA)} adapted path" if points_m is not None else ""
        colour = "#8e1b1b" if how.startswith("P refused") else "#444"
        self.path_legend.setText(f"{recorded}{adapted}<br><span style='color:{colour}'>{html.escape(how)}</span>")

    @QtCore.Slot(object)
    def _on_rehearsal_ghost(self, poses: object) -> None:
        """The rehearsing twin as the ghost arm; None: the rehearsal ended, the ghost goes."""
        self._rehearsal_ghost = poses is not None
        if poses is not None:
            self.rehearsal_ghost_frames += 1
        self.robot_view.set_ghost_poses(poses)  # type: ignore[arg-type]

    @QtCore.Slot(str, str)
    def _on_control_message(self, level: str, text: str) -> None:
        self.statusBar().showMessage(text, 10000)
        if level == "error":
            self.demos_panel.show_message(text, error=True)

    def _update_overlay(self) -> None:
        hand = self._control.hand_found and self.tracking_worker is not None
        state = self._teach_state
        if state == "Playing" and self._teach_phase == "approach":
            state = "Playing (approach)"
        elif state == "Playing" and self._teach_phase == "rehearsal":
            state = "Playing (rehearsing in simulation…)"
        self.camera_view.set_overlay(CameraOverlay(state, self._steps, self._loop, self._fps, hand,
                                                   self._control.control_active))

    def _refresh_indicator(self) -> None:
        # a camera that froze (no frame for a second) is as good as a lost hand
        fresh = time.monotonic() - self._last_frame_s < 1.0
        tracking_ok = self._control.hand_found and self.tracking_worker is not None and fresh
        control = self._control
        playing = self._teach_state.startswith("Playing") or self._teach_state == "Looping"
        # while a recording plays, the tile shows the recorded mode; else the live one
        grasp_mode = self._teach_grasp_mode if playing else control.grasp_mode
        self.mode_indicator.set_state(IndicatorState(
            self._teach_state, control.control_active, control.mapping, tracking_ok, self._device_status,
            control.paused, control.suspended, grasp_mode, None if playing else control.grasp_margin,
            None if playing else control.grasp_object, not playing and control.grasp_feasible,
            device_hint=self._device_hint, gesture=control.gesture, gesture_confidence=control.gesture_confidence,
            gesture_held=control.gesture_held))

    # -- calibration -----------------------------------------------------------------------
    def _calibration_text(self) -> str:
        name = self.settings.calibration
        return f"current: {name}" if name else "current: default Seed-B ranges"

    @QtCore.Slot(int)
    def _on_mapping_chosen(self, _index: int) -> None:
        name = str(self.mapping_combo.currentData())
        self.settings.mapping = name
        self._control = ControlStatus(self._control.hand_found, False, name)
        self.control_worker.request_mapping.emit(name)
        self._choose_demo_act(name)   # the rebuilt loop waits for the pose afresh: the act's lead-in gives it
        self._refresh_indicator()

    @QtCore.Slot(str)
    def _on_worker_mapping(self, name: str) -> None:
        """The control worker chose another mapping (the Panda cannot use the joint one)."""
        index = self.mapping_combo.findData(name)
        if index >= 0 and index != self.mapping_combo.currentIndex():
            self.mapping_combo.blockSignals(True)
            self.mapping_combo.setCurrentIndex(index)
            self.mapping_combo.blockSignals(False)
        self.settings.mapping = name
        self._choose_demo_act(name)
        self._refresh_indicator()

    @QtCore.Slot(str, str)
    def _on_calibration_changed(self, name: str, error: str) -> None:
        if error:
            self.statusBar().showMessage(error, 10000)
            self.settings.calibration = ""
        else:
            self.settings.calibration = name
        self.calibration_label.setText(self._calibration_text())
        if self.device_worker.device is not None:
            self._choose_demo_act(self.control_worker.mapping_name)   # the act maps through the new transform

    @QtCore.Slot()
    def open_calibration(self) -> None:
        """The wizard takes its frames from this window's tracking (started if it is not)."""
        from handteach.gui.calibration_wizard import CalibrationWizard

        if self.wizard is not None:
            self.wizard.raise_()
            return
        if self.tracking_worker is None:
            self.start_source(self.source_spec)
        wizard = CalibrationWizard(self.robot_name, self.active_source_spec, feed=self.tracking_worker,
                                   meshes=self._meshes.get(self.robot_name),  # type: ignore[arg-type]
                                   sources=["demo", "webcam:0", "webcam:1", "webcam:2"], parent=self)
        wizard.setAttribute(QtCore.Qt.WidgetAttribute.WA_DeleteOnClose)
        wizard.calibrated.connect(self._on_calibrated)
        wizard.source_requested.connect(self._on_wizard_source)
        wizard.finished.connect(self._on_wizard_closed)
        self.wizard = wizard
        # the hand in the camera is calibrating, not teaching: the arm stays still meanwhile
        self.control_worker.request_live_enabled.emit(False)
        wizard.show()

    @QtCore.Slot(str)
    def _on_wizard_source(self, spec: str) -> None:
        self.start_source(spec)
        if self.wizard is not None and self.tracking_worker is not None:
            self.wizard.set_feed(self.tracking_worker)  # type: ignore[attr-defined]

    @QtCore.Slot(object, bool)
    def _on_calibrated(self, profile: object, make_current: bool) -> None:
        self.statusBar().showMessage(f"calibration '{getattr(profile, 'name', '')}' saved", 10000)
        if make_current:
            self.control_worker.request_calibration.emit(profile)

    @QtCore.Slot(int)
    def _on_wizard_closed(self, _result: int) -> None:
        self.wizard = None
        self.control_worker.request_live_enabled.emit(True)   # armed once the hand re-takes the pose

    # -- help ------------------------------------------------------------------------------------
    @QtCore.Slot(bool)
    def show_guide(self, visible: bool) -> None:
        self.guide.set_demo(self.active_source_spec == "demo")
        self.guide.setVisible(visible)
        self.help_menu.set_guide_shown(visible)

    # -- banner, screenshot, close ------------------------------------------------------------
    def _show_banner(self, text: str | None, source: bool = False) -> None:
        self._banner_source = bool(text) and source
        self.banner.setText(text or "")
        self.banner.setVisible(bool(text))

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

    def _library_folder(self) -> Path:
        from handteach.teach.store import DemoLibrary

        return DemoLibrary(self.control_worker._library_dir).folder

    def shutdown(self) -> None:
        """End every worker thread (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._indicator_timer.stop()
        self.settings.robot = self.robot_name
        self.settings.backend = self.backend
        self.settings.source = self.source_spec
        self.settings.mapping = str(self.mapping_combo.currentData())
        self.settings.geometry = self.saveGeometry()
        try:
            if self._remember:
                save_settings(self.settings)
        except Exception:
            pass  # an unwritable config folder must not keep the window from closing
        if self.wizard is not None:
            self.wizard.close()
        self.stop_source()
        self._workspace_timer.stop()
        self.workspace_camera_worker.shutdown()
        self.generation_panel.job.shutdown()
        self.program_worker.shutdown()
        self.control_worker.shutdown()
        self.device_worker.shutdown()
        for tracker in self._stopping_trackers:
            tracker.join(5.0)
        self._stopping_trackers = []
        for view in self.findChildren(RobotView):
            view.shutdown()

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        self.shutdown()
        super().closeEvent(event)
