"""The calibration wizard: camera → workspace mapping from ≥ 6 prompted hand positions.

Pages: choose camera and robot → capture the prompted points (auto-capture once the hand is
steady for about a second, with a countdown) → the fit with residuals per point and overall
→ a live check where the robot ghost follows the hand → save as a named profile.

The fits and the refusals live in :mod:`handteach.mapping.calibration`; this module is only
the dialogue. Frames come from the main window's tracking worker (``frame_ready`` of any
QObject carrying :class:`TrackedFrame`), so the wizard never opens a camera itself.
"""

from __future__ import annotations

import datetime as dt
import threading
from collections.abc import Callable

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from handteach.gui.camera_view import CameraView
from handteach.gui.figure_grid import short_joint_names
from handteach.gui.robot_view import RobotView
from handteach.gui.tracking_worker import TrackedFrame
from handteach.hand.features import compute_features
from handteach.hand.landmarks import HandObservation
from handteach.mapping.calibration import (
    CalibrationError,
    CalibrationPoint,
    CalibrationProfile,
    CalibrationPrompt,
    CalibrationResult,
    check_profile_name,
    fit_calibration,
    save_profile,
    seed_b_joint_indices,
)
from handteach.mapping.calibration_capture import CaptureSequence, PointResidual, point_residuals, seed_b_arm_pose
from handteach.mapping.seed_b import SeedBMapping
from handteach.robot.kinematics import RobotModel
from handteach.robot.meshes import LinkMesh
from handteach.robot.profile import RobotProfile, available_robots, load_profile

ERROR_CSS = "color: #c62828; font-weight: bold;"


def link_poses_for(model: RobotModel, q_rad: np.ndarray) -> dict[str, np.ndarray]:
    return {name: model.frame_pose(q_rad, name) for name in model.frame_names()}


# link meshes by robot name: reading OBJ files is disk work (the Panda's take ~0.4 s), done once
_MESH_CACHE: dict[str, list[LinkMesh]] = {}


# where the demo hand should go: a prompt's place (with the arm it is for), or None: its own act
DemoDirector = Callable[[CalibrationPrompt | None, RobotProfile], None]


class _Shared:
    """State the pages share. The capture sequence is the one ``handteach calibrate`` runs."""

    def __init__(self, profile: RobotProfile, source: str, meshes: list[LinkMesh] | None) -> None:
        self.profile = profile
        self.source = source
        if meshes is not None:
            _MESH_CACHE[profile.name] = meshes
        self.meshes = _MESH_CACHE.get(profile.name)
        self.sequence = CaptureSequence(profile)
        self.model = self.sequence.model
        self.prompts = self.sequence.prompts
        self.points: list[CalibrationPoint] = self.sequence.points
        self.result: CalibrationResult | None = None
        self.residuals: list[PointResidual] = []
        self.last_observation: HandObservation | None = None
        self.director: DemoDirector | None = None   # set when the frames come from the demo hand

    def direct_demo_hand(self, prompt: CalibrationPrompt | None) -> None:
        if self.director is not None:
            self.director(prompt, self.profile)


class SetupPage(QtWidgets.QWizardPage):
    def __init__(self, shared: _Shared, sources: list[str]) -> None:
        super().__init__()
        self.shared = shared
        self.setTitle("Camera and robot")
        self.setSubTitle("Choose the camera that sees your hand and the arm to calibrate for.")
        form = QtWidgets.QFormLayout(self)
        self.source_combo = QtWidgets.QComboBox()
        for spec in dict.fromkeys([shared.source, *sources]):
            self.source_combo.addItem(spec, spec)
        self.robot_combo = QtWidgets.QComboBox()
        for name in available_robots():
            self.robot_combo.addItem(name, name)
        self.robot_combo.setCurrentIndex(max(self.robot_combo.findData(shared.profile.name), 0))
        form.addRow("Camera", self.source_combo)
        form.addRow("Robot", self.robot_combo)
        joint_count = sum(not p.hand_space for p in shared.prompts)
        hint = QtWidgets.QLabel(f"You will hold your hand still at {len(shared.prompts)} places: {joint_count} "
                                "for the joint mapping, then the rest with the wrist where the gripper is, for "
                                "the Cartesian mapping. Each is "
                                "captured automatically after about a second; a countdown shows how long. "
                                "With no camera, choose demo: the demo hand goes to each place by itself.")
        hint.setWordWrap(True)
        form.addRow(hint)


class CapturePage(QtWidgets.QWizardPage):
    _meshes_loaded = QtCore.Signal(str, object)   # robot name, list[LinkMesh] (from the loader thread)

    def __init__(self, shared: _Shared) -> None:
        super().__init__()
        self.shared = shared
        self._meshes_loaded.connect(self._on_meshes_loaded)
        self.setTitle("Capture the points")
        layout = QtWidgets.QGridLayout(self)
        self.camera = CameraView()
        self.camera.show_overlay = False
        self.camera.setMinimumSize(400, 300)
        self.target_view = RobotView()
        self.target_view.setMinimumSize(300, 300)
        self.prompt_label = QtWidgets.QLabel()
        self.prompt_label.setWordWrap(True)
        self.prompt_label.setStyleSheet("font-size: 16pt; font-weight: bold;")
        self.countdown_label = QtWidgets.QLabel()
        self.countdown_label.setStyleSheet("font-size: 26pt; font-weight: bold; color: #1f5fbf;")
        self.message_label = QtWidgets.QLabel()
        self.message_label.setWordWrap(True)
        self.redo_button = QtWidgets.QPushButton("Redo the last point")
        self.restart_button = QtWidgets.QPushButton("Start over")
        layout.addWidget(self.prompt_label, 0, 0, 1, 2)
        layout.addWidget(self.camera, 1, 0)
        layout.addWidget(self.target_view, 1, 1)
        layout.addWidget(self.countdown_label, 2, 0)
        buttons = QtWidgets.QHBoxLayout()
        buttons.addWidget(self.redo_button)
        buttons.addWidget(self.restart_button)
        layout.addLayout(buttons, 2, 1)
        layout.addWidget(self.message_label, 3, 0, 1, 2)
        self.redo_button.clicked.connect(self.redo_last)
        self.restart_button.clicked.connect(self.restart)

    def initializePage(self) -> None:
        profile = self.shared.profile
        if self.shared.meshes is not None:
            self.target_view.set_robot(profile, self.shared.meshes)
        else:
            # read the meshes on a thread; the target arm appears when they are there
            def load() -> None:
                from handteach.robot.meshes import VIEW_FACES_PER_LINK, load_link_meshes

                try:
                    meshes = load_link_meshes(profile.urdf_path, profile.package_dir, VIEW_FACES_PER_LINK)
                except Exception:
                    meshes = []   # no drawing of the arm; the capture itself still works
                self._meshes_loaded.emit(profile.name, meshes)

            threading.Thread(target=load, name="wizard-meshes", daemon=True).start()
        self._show_prompt()

    @QtCore.Slot(str, object)
    def _on_meshes_loaded(self, robot: str, meshes: object) -> None:
        _MESH_CACHE[robot] = meshes  # type: ignore[assignment]
        if robot == self.shared.profile.name:
            self.shared.meshes = meshes  # type: ignore[assignment]
            self.target_view.set_robot(self.shared.profile, self.shared.meshes)
            prompts = self.shared.prompts
            q_rad = prompts[min(self.index, len(prompts) - 1)].q_rad
            self.target_view.set_link_poses(link_poses_for(self.shared.model, q_rad))

    @property
    def index(self) -> int:
        return len(self.shared.points)

    def _show_prompt(self) -> None:
        prompts = self.shared.prompts
        self.shared.sequence.steady.reset()
        if self.index >= len(prompts):
            self.prompt_label.setText(f"All {len(prompts)} points captured. Press Next for the fit.")
            self.countdown_label.setText("✓")
        else:
            prompt = prompts[self.index]
            self.shared.direct_demo_hand(prompt)   # the demo hand goes there and holds still
            self.prompt_label.setText(f"Point {self.index + 1} of {len(prompts)}: hold your hand {prompt.text}, "
                                      "as the arm on the right stands, and keep it still.")
            self.target_view.set_link_poses(link_poses_for(self.shared.model, prompt.q_rad))
            self.countdown_label.setText("")
        self.redo_button.setEnabled(self.index > 0)
        self.completeChanged.emit()

    def isComplete(self) -> bool:
        return self.index >= len(self.shared.prompts)

    def show_message(self, text: str, error: bool = False) -> None:
        self.message_label.setStyleSheet(ERROR_CSS if error else "")
        self.message_label.setText(text)

    @QtCore.Slot()
    def redo_last(self) -> None:
        if self.shared.sequence.redo_last():
            self.show_message("the last point was removed: capture it again")
            self._show_prompt()

    @QtCore.Slot()
    def restart(self) -> None:
        self.shared.sequence.restart()
        self.show_message("")
        self._show_prompt()

    def on_frame(self, frame: TrackedFrame) -> None:
        self.camera.set_frame(frame.image, frame.observation)  # type: ignore[arg-type]
        if self.isComplete():
            return
        event = self.shared.sequence.feed(frame.observation, frame.capture_time_s)
        if event.refused:
            self.show_message(event.refused, error=True)
            return
        if event.point is None:
            self.countdown_label.setText(f"{event.seconds_left:.1f} s" if event.hand_seen else "")
            if not event.hand_seen:
                self.show_message(event.status, error=True)
            elif self.message_label.text().startswith("no hand"):
                self.show_message("")
            return
        self.show_message(event.status)
        self._show_prompt()


class FitPage(QtWidgets.QWizardPage):
    """Runs the fit on a thread of its own (solvers are no GUI-thread work) and shows it."""

    _fitted = QtCore.Signal(int, object, object, str)   # run, CalibrationResult or None, residuals, error

    def __init__(self, shared: _Shared) -> None:
        super().__init__()
        self.shared = shared
        self._run = 0
        self.fitting = False
        self._fitted.connect(self._on_fitted)
        self.setTitle("The fit")
        self.setSubTitle("How far each captured point lies from the fitted mapping.")
        layout = QtWidgets.QVBoxLayout(self)
        self.table = QtWidgets.QTableWidget(0, 7)
        self.table.setHorizontalHeaderLabels(["point", "hand [px]", "gripper [mm]", "waist [rad]", "shoulder [rad]",
                                              "elbow [rad]", "RMS [rad]"])
        self.table.horizontalHeaderItem(1).setToolTip("how far the captured hand is from where the fit puts it")
        self.table.horizontalHeaderItem(2).setToolTip("how far the gripper lands from the prompted pose")
        self.table.horizontalHeader().setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.Stretch)
        self.table.verticalHeader().setVisible(False)   # the "point" column numbers the rows
        self.overall_label = QtWidgets.QLabel()
        self.overall_label.setStyleSheet("font-size: 13pt; font-weight: bold;")
        self.cartesian_label = QtWidgets.QLabel()
        self.cartesian_label.setWordWrap(True)
        self.error_label = QtWidgets.QLabel()
        self.error_label.setWordWrap(True)
        self.error_label.setStyleSheet(ERROR_CSS)
        layout.addWidget(self.table)
        layout.addWidget(self.overall_label)
        layout.addWidget(self.cartesian_label)
        layout.addWidget(self.error_label)

    def initializePage(self) -> None:
        self.shared.result = None
        self.table.setRowCount(0)
        # the arm's own names for Seed B's waist, shoulder and elbow (the Panda's joint1..3)
        profile = self.shared.profile
        names = short_joint_names(profile.arm_joints)
        for col, j in enumerate(seed_b_joint_indices(profile), start=3):
            self.table.horizontalHeaderItem(col).setText(f"{names[j]} [rad]")
        self.error_label.clear()
        self.overall_label.clear()
        self.cartesian_label.clear()
        self._run += 1
        run = self._run
        points, profile = list(self.shared.points), self.shared.profile
        self.fitting = True
        self.overall_label.setText("fitting…")

        def fit() -> None:
            try:
                result = fit_calibration(points, profile)
                self._fitted.emit(run, result, point_residuals(points, result, profile), "")
            except CalibrationError as exc:
                self._fitted.emit(run, None, [], str(exc))
            except Exception as exc:  # a solver failure is a message, not a dead thread
                self._fitted.emit(run, None, [], f"the fit failed: {exc}")

        threading.Thread(target=fit, name="calibration-fit", daemon=True).start()
        self.completeChanged.emit()

    @QtCore.Slot(int, object, object, str)
    def _on_fitted(self, run: int, result: object, point_figures: object, error: str) -> None:
        if run != self._run:
            return   # the operator went back and forth: an older fit
        self.fitting = False
        self.overall_label.clear()
        if not isinstance(result, CalibrationResult):
            self.error_label.setText(f"{error}\n\nGo Back to capture the points again.")
            self.completeChanged.emit()
            return
        self.shared.result = result
        figures: list[PointResidual] = list(point_figures)  # type: ignore[call-overload]
        self.shared.residuals = figures
        residuals = result.joint.residuals_rad
        space = [p for p in self.shared.points if p.prompt.hand_space]
        space_mm = ([f"{float(r) * 1000:.1f}" for r in result.cartesian.residuals_m]
                    if result.cartesian is not None and space else ["–"] * len(space))
        self.table.setRowCount(len(residuals) + len(space))
        rows: list[tuple[list[str], str]] = [
            ([f"{fig.index}", f"{fig.residual_px:.1f}", f"{fig.residual_mm:.1f}", *(f"{v:.3f}" for v in r),
              f"{fig.residual_rad:.3f}"], fig.prompt) for r, fig in zip(residuals, figures, strict=True)]
        # hand-space points: the Cartesian fit's residual (the wrist mapped vs the gripper)
        rows += [([f"{len(residuals) + k}", "–", mm, "–", "–", "–", "–"], point.prompt.text)
                 for k, (point, mm) in enumerate(zip(space, space_mm, strict=True), start=1)]
        for row, (values, tip) in enumerate(rows):
            for col, value in enumerate(values):
                item = QtWidgets.QTableWidgetItem(value)
                item.setToolTip(tip)
                self.table.setItem(row, col, item)
        worst_px = max(f.residual_px for f in figures)
        worst_mm = max(f.residual_mm for f in figures)
        self.overall_label.setText(f"overall: {result.joint.rms_rad:.3f} rad RMS (joint mapping); "
                                   f"worst {worst_px:.1f} px, {worst_mm:.1f} mm")
        if result.cartesian is not None:
            c = result.cartesian
            self.cartesian_label.setText(
                f"Cartesian (hand space, {len(c.residuals_m)} points): {c.rms_m * 1000:.1f} mm RMS, worst "
                f"{float(np.max(c.residuals_m)) * 1000:.1f} mm, scale {c.transform.scale:.2f} (robot m per hand m)")
        else:
            self.cartesian_label.setText(result.cartesian_note)
        self.completeChanged.emit()

    def cleanupPage(self) -> None:
        self._run += 1          # Back while fitting: that fit's answer is dropped
        self.fitting = False

    def isComplete(self) -> bool:
        return self.shared.result is not None


class LiveCheckPage(QtWidgets.QWizardPage):
    def __init__(self, shared: _Shared) -> None:
        super().__init__()
        self.shared = shared
        self.setTitle("Live check")
        self.setSubTitle("Move your hand: the translucent arm follows it with the new mapping.")
        layout = QtWidgets.QHBoxLayout(self)
        self.camera = CameraView()
        self.camera.show_overlay = False
        self.view = RobotView()
        self.view.setMinimumSize(360, 320)
        layout.addWidget(self.camera, 1)
        layout.addWidget(self.view, 1)
        self.mapping: SeedBMapping | None = None
        self.last_ghost_q: np.ndarray | None = None

    def initializePage(self) -> None:
        # the capture page has read the meshes by now (None: read here, a rare fallback)
        self.view.set_robot(self.shared.profile, self.shared.meshes)
        self.view.set_link_poses(link_poses_for(self.shared.model, self.shared.profile.home_rad))
        result = self.shared.result
        self.mapping = SeedBMapping(result.joint.config, self.shared.profile) if result is not None else None
        self.shared.direct_demo_hand(None)   # the demo hand moves again: the ghost follows it

    def on_frame(self, frame: TrackedFrame) -> None:
        self.camera.set_frame(frame.image, frame.observation)  # type: ignore[arg-type]
        observation = frame.observation
        if self.mapping is None or observation is None or not observation.is_valid():
            self.view.set_ghost_poses(None)
            return
        q = seed_b_arm_pose(self.mapping, compute_features(observation), self.shared.profile)
        self.last_ghost_q = q
        self.view.set_ghost_poses(link_poses_for(self.shared.model, q))


class SavePage(QtWidgets.QWizardPage):
    saved = QtCore.Signal(object, str)   # CalibrationProfile, error ("" when saved)

    def __init__(self, shared: _Shared) -> None:
        super().__init__()
        self.shared = shared
        self.setTitle("Save")
        form = QtWidgets.QFormLayout(self)
        self.name_edit = QtWidgets.QLineEdit("calibration-" + dt.datetime.now().strftime("%Y%m%d-%H%M"))
        self.make_current = QtWidgets.QCheckBox("use it now and at the next start")
        self.make_current.setChecked(True)
        self.message_label = QtWidgets.QLabel()
        self.message_label.setWordWrap(True)
        form.addRow("Name", self.name_edit)
        form.addRow(self.make_current)
        form.addRow(self.message_label)
        self.profile: CalibrationProfile | None = None
        self._saving = False
        self._done = False
        self.saved.connect(self._on_saved)

    def validatePage(self) -> bool:
        if self._done:
            return True
        if self._saving:
            return False
        try:
            name = check_profile_name(self.name_edit.text())
        except CalibrationError as exc:
            self.message_label.setStyleSheet(ERROR_CSS)
            self.message_label.setText(str(exc))
            return False
        result = self.shared.result
        assert result is not None
        profile = CalibrationProfile.from_result(name, self.shared.profile.name, self.shared.source, result,
                                                 self.shared.points)
        self._saving = True
        self.message_label.setStyleSheet("")
        self.message_label.setText("saving…")

        def write() -> None:  # the GUI thread does not wait on the disk
            try:
                save_profile(profile)
                self.saved.emit(profile, "")
            except Exception as exc:
                self.saved.emit(profile, str(exc))

        threading.Thread(target=write, name="calibration-save", daemon=True).start()
        return False

    @QtCore.Slot(object, str)
    def _on_saved(self, profile: object, error: str) -> None:
        self._saving = False
        if error:
            self.message_label.setStyleSheet(ERROR_CSS)
            self.message_label.setText(f"could not save: {error}")
            return
        self.profile = profile  # type: ignore[assignment]
        self._done = True
        self.wizard().accept()


class CalibrationWizard(QtWidgets.QWizard):
    """Emits ``calibrated(profile, make_current)`` when a profile was saved."""

    calibrated = QtCore.Signal(object, bool)
    source_requested = QtCore.Signal(str)     # the operator chose another camera on the first page

    def __init__(self, robot: str, source: str, feed: QtCore.QObject | None = None,
                 meshes: list[LinkMesh] | None = None, sources: list[str] | None = None,
                 parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Calibrate camera → workspace")
        self.resize(1000, 680)
        self.shared = _Shared(load_profile(robot), source, meshes)
        self.setup_page = SetupPage(self.shared, sources or ["demo", "webcam:0", "webcam:1"])
        self.capture_page = CapturePage(self.shared)
        self.fit_page = FitPage(self.shared)
        self.live_page = LiveCheckPage(self.shared)
        self.save_page = SavePage(self.shared)
        for page in (self.setup_page, self.capture_page, self.fit_page, self.live_page, self.save_page):
            self.addPage(page)
        self._feed: QtCore.QObject | None = None
        if feed is not None:
            self.set_feed(feed)
        self.currentIdChanged.connect(self._on_page)
        self.accepted.connect(self._on_accepted)

    def set_feed(self, feed: QtCore.QObject) -> None:
        """Where TrackedFrames come from (the main window's tracking worker, or a test)."""
        if self._feed is not None:
            try:
                self._feed.frame_ready.disconnect(self.on_frame)  # type: ignore[attr-defined]
            except (RuntimeError, TypeError):
                pass
        self._feed = feed
        feed.frame_ready.connect(self.on_frame)  # type: ignore[attr-defined]
        direct = getattr(feed, "direct_demo_hand", None)
        self.shared.director = None
        if direct is not None:
            def director(prompt: CalibrationPrompt | None, profile: RobotProfile) -> None:
                direct(prompt, profile)

            self.shared.director = director
            if self.currentPage() is self.capture_page:
                self.shared.direct_demo_hand(self.shared.sequence.current_prompt)

    @QtCore.Slot(int)
    def _on_page(self, _page_id: int) -> None:
        if self.currentPage() is self.capture_page:
            source = str(self.setup_page.source_combo.currentData())
            robot = str(self.setup_page.robot_combo.currentData())
            if robot != self.shared.profile.name:
                director = self.shared.director
                self.shared.__init__(load_profile(robot), source, None)  # type: ignore[misc]
                self.shared.director = director
                self.capture_page.initializePage()
            if source != self.shared.source:
                self.shared.source = source
                self.source_requested.emit(source)

    @QtCore.Slot(object)
    def on_frame(self, frame: TrackedFrame) -> None:
        page = self.currentPage()
        if page is self.capture_page:
            self.capture_page.on_frame(frame)
        elif page is self.live_page:
            self.live_page.on_frame(frame)

    def done(self, result: int) -> None:
        self.shared.direct_demo_hand(None)   # the demo hand goes back to its own act
        super().done(result)
        for view in self.findChildren(RobotView):
            view.shutdown()   # each wizard is made anew: its views' render threads end with it

    @QtCore.Slot()
    def _on_accepted(self) -> None:
        if self.save_page.profile is not None:
            self.calibrated.emit(self.save_page.profile, self.save_page.make_current.isChecked())

    def grab_window(self) -> QtGui.QImage:
        image = self.grab().toImage()
        painter = QtGui.QPainter(image)
        for view in self.findChildren(RobotView):
            if view.isVisible():
                painter.drawImage(QtCore.QRect(view.mapTo(self, QtCore.QPoint(0, 0)), view.size()),
                                  view.grab_image())
        painter.end()
        return image
