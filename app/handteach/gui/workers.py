"""Everything that can block runs here, off the GUI thread.

- ``DeviceWorker`` owns the arm: connect/disconnect/commands run on its own QThread, and a
  timer there polls the arm's state and link poses at ≤ 60 Hz and sends snapshots.
- Widgets only receive signals; the GUI thread never waits on a camera, model, solver,
  disk or network. ``shutdown()`` on each worker ends its thread.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore

from handteach.core.hand import HandObservation
from handteach.devices.base import Device, DeviceState

FloatArray = NDArray[np.float64]

MAX_SIGNAL_HZ = 60.0
AUTO_SOURCE = "auto"        # the default: the first webcam, or the demo hand where there is none
AUTO_CAMERA = "webcam:0"
# The 3D view follows the arm at 30 Hz: smooth for an arm, and half the software-GL cost
# of 60 Hz on machines without a GPU.
DEVICE_POLL_HZ = 30.0


@dataclass(frozen=True)
class DeviceSnapshot:
    """What the GUI shows of the arm at one instant."""

    state: DeviceState
    link_poses: dict[str, FloatArray] = field(default_factory=dict)    # T_link_to_base
    object_poses: dict[str, FloatArray] = field(default_factory=dict)  # T_object_to_base (movable ones)
    command_latency_ms: float | None = None   # last move_to call, request to return
    wall_time_s: float = 0.0


def _pose_matrix(pos: FloatArray, quat_xyzw: FloatArray) -> FloatArray:
    x, y, z, w = quat_xyzw
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = pos
    return T


def make_gui_device(backend: str, robot: str, scene: str | None = None) -> Device:
    """The device a GUI session drives (a realtime clock for the simulated arm)."""
    from handteach.core.robot_profile import load_profile

    profile = load_profile(robot)
    if backend == "sim":
        from handteach.devices.sim import SimDevice

        return SimDevice(profile, scene=scene, realtime=True)
    from handteach.devices import make_device

    return make_device(backend, profile)


def _end_worker_thread(worker: QtCore.QObject, thread: QtCore.QThread, timeout_ms: int) -> None:
    """Run the worker's ``_shutdown_in_thread`` slot on its own thread, then end that thread."""
    if not thread.isRunning():
        return
    QtCore.QMetaObject.invokeMethod(worker, "_shutdown_in_thread", QtCore.Qt.ConnectionType.BlockingQueuedConnection)
    thread.quit()
    thread.wait(timeout_ms)


class DeviceWorker(QtCore.QObject):
    """Owns one device on a worker thread. Call its slots through queued signals only."""

    snapshot = QtCore.Signal(object)          # DeviceSnapshot
    connected_changed = QtCore.Signal(bool, str)  # connected, description
    robot_ready = QtCore.Signal(object, object, object)   # profile, link meshes, scene (3D view content)
    message = QtCore.Signal(str, str)         # level ("info" | "error"), text
    # sent by the owner (GUI thread) and run on the worker thread
    request_connect = QtCore.Signal(str, str, object)    # backend, robot, scene or None
    request_disconnect = QtCore.Signal()
    request_move = QtCore.Signal(object, float)           # q_rad, moving_time_s
    request_home = QtCore.Signal(float)
    request_robot_view = QtCore.Signal(str, object)      # robot, scene: only the 3D content, no device

    def __init__(self, poll_hz: float = DEVICE_POLL_HZ) -> None:
        super().__init__()
        self._poll_interval_ms = int(round(1000.0 / min(poll_hz, MAX_SIGNAL_HZ)))
        self._device: Device | None = None
        self._device_lock = threading.Lock()
        self._timer: QtCore.QTimer | None = None
        self._latency_ms: float | None = None
        self._movable_objects: list[str] = []
        self._fk_model: object = None
        self._thread = QtCore.QThread()
        self._thread.setObjectName("device-worker")
        self.moveToThread(self._thread)
        self._thread.started.connect(self._on_started)
        self.request_connect.connect(self._connect)
        self.request_disconnect.connect(self._disconnect)
        self.request_move.connect(self._move)
        self.request_home.connect(self._home)
        self.request_robot_view.connect(self._load_robot)
        self._meshes: dict[str, list] = {}
        self._thread.start()

    # -- thread-safe accessors (any thread) -----------------------------------------------
    @property
    def device(self) -> Device | None:
        with self._device_lock:
            return self._device

    def stop_now(self) -> None:
        """Halt the arm without waiting for the worker's queue (the STOP button)."""
        device = self.device
        if device is not None and device.connected:
            # a short thread of its own: the device lock must never stall the GUI thread
            threading.Thread(target=self._safe_stop, args=(device,), name="device-stop", daemon=True).start()

    def _safe_stop(self, device: Device) -> None:
        try:
            device.stop()
        except Exception as exc:  # report, never raise into Qt
            self.message.emit("error", f"stop failed: {exc}")

    def shutdown(self, timeout_ms: int = 3000) -> None:
        """Disconnect the device and end the worker thread (call from the GUI thread)."""
        _end_worker_thread(self, self._thread, timeout_ms)

    # -- worker thread ---------------------------------------------------------------------
    @QtCore.Slot()
    def _on_started(self) -> None:
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(self._poll_interval_ms)
        self._timer.timeout.connect(self._poll)

    @QtCore.Slot()
    def _shutdown_in_thread(self) -> None:
        if self._timer is not None:
            self._timer.stop()
        self._disconnect()

    @QtCore.Slot(str, str, object)
    def _connect(self, backend: str, robot: str, scene: object) -> None:
        self._disconnect()
        try:
            device = make_gui_device(backend, robot, scene if isinstance(scene, str) else None)
            device.connect()
        except Exception as exc:
            self.message.emit("error", f"could not connect the {backend} arm '{robot}': {exc}")
            self.connected_changed.emit(False, "")
            return
        with self._device_lock:
            self._device = device
        scene_obj = getattr(device, "scene", None)
        self._emit_robot(device.profile, scene_obj)
        self._movable_objects = [o.name for o in scene_obj.objects if o.mass_kg > 0] if scene_obj else []
        if self._timer is not None:
            self._timer.start()
        self.connected_changed.emit(True, f"{backend}: {device.profile.display_name}")
        self.message.emit("info", f"connected to the {backend} {device.profile.display_name}")

    def _emit_robot(self, profile: object, scene: object) -> None:
        """Link meshes for the 3D view, read here: OBJ files are disk work."""
        from handteach.gui.urdf_meshes import load_link_meshes

        name = getattr(profile, "name", "")
        if name not in self._meshes:
            try:
                self._meshes[name] = load_link_meshes(profile.urdf_path, profile.package_dir)  # type: ignore[attr-defined]
            except Exception as exc:
                self.message.emit("error", f"cannot draw the arm: {exc}")
                self._meshes[name] = []
        self.robot_ready.emit(profile, self._meshes[name], scene)

    @QtCore.Slot(str, object)
    def _load_robot(self, robot: str, scene: object) -> None:
        from handteach.core.robot_profile import load_profile
        from handteach.core.scene import load_scene

        try:
            profile = load_profile(robot)
            scene_obj = scene if not isinstance(scene, str | type(None)) else load_scene(scene or profile.default_scene)
        except Exception as exc:
            self.message.emit("error", f"cannot load the arm '{robot}': {exc}")
            return
        self._emit_robot(profile, scene_obj)

    @QtCore.Slot()
    def _disconnect(self) -> None:
        with self._device_lock:
            device, self._device = self._device, None
        if device is None:
            return
        if self._timer is not None:
            self._timer.stop()
        try:
            device.disconnect()
        except Exception as exc:
            self.message.emit("error", f"disconnect failed: {exc}")
        self.connected_changed.emit(False, "")

    @QtCore.Slot(object, float)
    def _move(self, q_rad: object, moving_time_s: float) -> None:
        device = self.device
        if device is None:
            self.message.emit("error", "no arm connected: connect one in the device panel")
            return
        t0 = time.perf_counter()
        try:
            report = device.move_to(np.asarray(q_rad, dtype=float), moving_time_s, blocking=False)
        except Exception as exc:
            self.message.emit("error", f"move failed: {exc}")
            return
        self._latency_ms = (time.perf_counter() - t0) * 1000.0
        if not report.sent or report.clipped:
            self.message.emit("error" if not report.sent else "info", report.message())

    @QtCore.Slot(float)
    def _home(self, moving_time_s: float) -> None:
        device = self.device
        if device is not None:
            self._move(device.profile.home_rad, moving_time_s)

    def _fk_poses(self, device: Device, state: DeviceState) -> dict[str, FloatArray]:
        """Link poses from the joint state, for backends without a simulator (null, real arms)."""
        from handteach.core.kinematics import RobotModel

        if self._fk_model is None or self._fk_model.profile.name != device.profile.name:  # type: ignore[attr-defined]
            self._fk_model = RobotModel(device.profile)
        model = self._fk_model
        q = np.asarray(state.q_rad, dtype=float)
        return {name: model.frame_pose(q, name) for name in model.frame_names()}  # type: ignore[attr-defined]

    @QtCore.Slot()
    def _poll(self) -> None:
        device = self.device
        if device is None:
            return
        try:
            state = device.state()
            link_poses = device.link_poses() if hasattr(device, "link_poses") else self._fk_poses(device, state)
            objects = {}
            for name in self._movable_objects:
                pos, quat = device.object_pose(name)  # type: ignore[attr-defined]
                objects[name] = _pose_matrix(pos, quat)
        except Exception as exc:
            self.message.emit("error", f"the arm stopped answering: {exc}")
            self._disconnect()
            return
        self.snapshot.emit(DeviceSnapshot(state, link_poses, objects, self._latency_ms, time.monotonic()))
        if state.error:
            self.message.emit("error", state.error)
            self._disconnect()


# -- capture + tracking ------------------------------------------------------------------------
@dataclass(frozen=True)
class TrackedFrame:
    """One frame for the camera view (image already converted off the GUI thread)."""

    image: object                     # QtGui.QImage, or None when the source draws nothing
    observation: HandObservation | None
    fps: float                        # tracked frames per second (smoothed)
    frame_index: int
    capture_time_s: float


class LatestValue:
    """A one-slot mailbox: the consumer always gets the newest value, older ones are dropped."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value: object = None
        self._has = False

    def put(self, value: object) -> bool:
        """Store; True if the slot was empty (the consumer needs a wake-up)."""
        with self._lock:
            was_empty = not self._has
            self._value, self._has = value, True
            return was_empty

    def take(self) -> tuple[bool, object]:
        with self._lock:
            value, has = self._value, self._has
            self._value, self._has = None, False
            return has, value


ObservationSink = Callable[[HandObservation | None, float], None]


class TrackingWorker(QtCore.QObject):
    """Opens a source and runs the tracker (handteach.tracking's TrackerThread) off the GUI thread.

    Every observation (or None: no hand) goes to ``sink`` at the tracker's full rate; the
    camera view gets frames through ``frame_ready`` at most ``max_hz`` times a second, with
    the image already converted for Qt.
    """

    frame_ready = QtCore.Signal(object)   # TrackedFrame
    error = QtCore.Signal(str)            # the source failed: a message for the operator
    resolved = QtCore.Signal(str, str)    # "auto" became this source spec; a note for the operator
    ended = QtCore.Signal(str)            # the source ran out (a video's end)

    def __init__(self, spec: str, sink: ObservationSink | None = None, max_hz: float = MAX_SIGNAL_HZ,
                 loop_demo: bool = True, loop_video: bool = False) -> None:
        super().__init__()
        self.spec = spec
        self._loop_video = loop_video
        self._sink = sink
        self._min_emit_interval_s = 1.0 / min(max_hz, MAX_SIGNAL_HZ)
        self._loop_demo = loop_demo
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_emit_s = 0.0
        self._frame_times: deque[float] = deque(maxlen=90)
        self.frames_tracked = 0
        self.frames_emitted = 0

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="handteach-source", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Ask the threads to end and return at once (the GUI thread never waits on a camera);
        from now on no observation reaches ``sink``. :meth:`join` waits for the end."""
        self._stop.set()

    def join(self, timeout_s: float = 5.0) -> bool:
        """Stop and wait for the threads (shutdown): True once they have ended."""
        self._stop.set()
        thread = self._thread
        if thread is None:
            return True
        thread.join(timeout_s)
        return not thread.is_alive()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        from handteach.tracking.mediapipe_tracker import TrackerThread
        from handteach.tracking.sources import open_source

        try:
            if self._stop.is_set():
                return
            if self.spec == AUTO_SOURCE:
                source = self._open_auto_source()
            else:
                source = open_source(self.spec, paced=True, **self._source_options(self.spec))
        except Exception as exc:  # camera missing, file unreadable
            if not self._stop.is_set():
                self.error.emit(str(exc))
            return
        if self._stop.is_set():   # stopped while the camera opened
            source.close()
            return
        tracker = TrackerThread(source, on_result=self._on_result)
        try:
            tracker.start()
            while not self._stop.is_set():
                if tracker.finished.wait(0.05):
                    if tracker.error:
                        self.error.emit(tracker.error)
                    else:
                        self.ended.emit(f"{source.name}: end of the source")
                    break
        except Exception as exc:
            self.error.emit(str(exc))
        finally:
            tracker.stop()

    def _source_options(self, spec: str) -> dict[str, bool]:
        is_demo = spec == "demo"
        looped = (is_demo and self._loop_demo) or (not is_demo and self._loop_video
                                                    and not spec.startswith("webcam"))
        return {"loop": True} if looped else {}

    def _open_auto_source(self) -> Any:
        """The first webcam where there is one, else the demo hand (on this worker thread:
        probing a camera can take a moment)."""
        from handteach.tracking.sources import SourceError, open_source

        try:
            source = open_source(AUTO_CAMERA, paced=True)
        except SourceError as exc:
            source = open_source("demo", paced=True, **self._source_options("demo"))
            self.resolved.emit("demo", f"no camera found ({exc}): showing the demo hand")
            return source
        self.resolved.emit(AUTO_CAMERA, "tracking webcam 0")
        return source

    def _on_result(self, result: object) -> None:
        """On the tracking thread: feed the control loop, then (throttled) the camera view."""
        from handteach.gui.camera_view import bgr_to_qimage

        if self._stop.is_set():
            return   # a stopped source must never feed the control loop beside its successor
        frame = result.frame  # type: ignore[attr-defined]
        observation = result.observation  # type: ignore[attr-defined]
        if self._sink is not None:
            self._sink(observation, frame.capture_time_s)
        self.frames_tracked += 1
        self._frame_times.append(frame.capture_time_s)
        now = time.monotonic()
        if now - self._last_emit_s < self._min_emit_interval_s:
            return
        self._last_emit_s = now
        times = self._frame_times
        fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 0.0
        self.frames_emitted += 1
        self.frame_ready.emit(TrackedFrame(bgr_to_qimage(frame.image), observation, fps, frame.index,
                                           frame.capture_time_s))


# -- teach + live control ----------------------------------------------------------------------
@dataclass(frozen=True)
class ControlStatus:
    """What the mode indicator needs from the control loop."""

    hand_found: bool
    control_active: bool
    mapping: str
    ghost_link_poses: dict[str, FloatArray] | None = None   # the commanded target, T_link_to_base
    ghost_q_rad: FloatArray | None = None                   # the commanded target's joints
    grasp_center_m: FloatArray | None = None                # recommended grasp (Cartesian mode), base frame
    capture_to_command_ms: float | None = None              # last live command, frame capture → arm
    paused: bool = False       # disarmed (STOP, a playback's end, a new source...): the hand must re-take the pose
    suspended: bool = False    # live control is off while the calibration wizard is open


class ControlWorker(QtCore.QObject):
    """Teach state machine, demonstration library and live control on one worker thread.

    Keys, selections and library changes arrive as queued signals; observations arrive from
    the tracking thread through a one-slot mailbox, so a slow step drops old hands instead
    of queueing them. Playback runs on the teach machine's own thread.
    """

    teach_changed = QtCore.Signal(object)         # TeachSnapshot
    demos_listed = QtCore.Signal(object, object)   # list[DemoEntry], name to select or None
    path_ready = QtCore.Signal(object)             # (n, 3) end-effector path [m] or None
    status_changed = QtCore.Signal(object)         # ControlStatus
    message = QtCore.Signal(str, str)              # level, text
    # requests (queued onto the worker thread)
    request_key = QtCore.Signal(str)
    request_select = QtCore.Signal(str)
    request_rename = QtCore.Signal(str, str)
    request_delete = QtCore.Signal(str)
    request_refresh = QtCore.Signal()
    request_device = QtCore.Signal(object)         # Device or None
    request_source_name = QtCore.Signal(str)
    request_mapping = QtCore.Signal(str)           # joint | cartesian
    request_calibration = QtCore.Signal(object)    # CalibrationProfile, a profile name, or None (defaults)
    calibration_changed = QtCore.Signal(str, str)  # name ("" = defaults), error ("" = none)
    mapping_changed = QtCore.Signal(str)           # the worker chose another mapping (e.g. the Panda: cartesian)
    device_detached = QtCore.Signal()              # answer to request_device(None): no more commands go out
    request_live_enabled = QtCore.Signal(bool)     # False: live control off (the calibration wizard is open)
    _observation_waiting = QtCore.Signal()

    def __init__(self, robot: str = "px100", library_dir: object = None, mapping: str = "joint",
                 status_hz: float = 30.0) -> None:
        super().__init__()
        self.robot = robot
        self.mapping_name = mapping
        self._library_dir = library_dir
        self._status_interval_s = 1.0 / min(status_hz, MAX_SIGNAL_HZ)
        self._last_status_s = 0.0
        self._mailbox = LatestValue()
        self._device: Device | None = None
        self._source_name = ""
        self._teach: object = None
        self._library: object = None
        self._live: object = None
        self._model: object = None
        self._last_status: ControlStatus | None = None
        self._hand_found = False
        self._control_active = False
        self._paused = False
        self._suspended = False
        self._was_playing = False
        self._commanded_q: FloatArray | None = None
        self._last_teach_state: object = None
        self._latency_ms: float | None = None
        self._ghost_model: object = None
        self._last_ghost: dict[str, FloatArray] | None = None
        self._last_ghost_s = 0.0
        self._watchdog_timer: QtCore.QTimer | None = None
        self.seed_b_config: object = None   # SeedBConfig from the current calibration; None: defaults
        self.workspace: object = None       # WorkspaceTransform from the current calibration; None: defaults
        self.calibration_name = ""
        self._thread = QtCore.QThread()
        self._thread.setObjectName("control-worker")
        self.moveToThread(self._thread)
        self._thread.started.connect(self._on_started)
        self.request_key.connect(self._press)
        self.request_select.connect(self._select)
        self.request_rename.connect(self._rename)
        self.request_delete.connect(self._delete)
        self.request_refresh.connect(self._refresh)
        self.request_device.connect(self._set_device)
        self.request_source_name.connect(self._set_source_name)
        self.request_mapping.connect(self._set_mapping)
        self.request_calibration.connect(self._set_calibration)
        self.request_live_enabled.connect(self._set_live_enabled)
        self._observation_waiting.connect(self._drain_observation)
        self._thread.start()

    # -- any thread ------------------------------------------------------------------------
    def submit_observation(self, observation: HandObservation | None, capture_time_s: float) -> None:
        """The tracking worker's sink: keep the newest hand, wake the worker if it sleeps."""
        if self._mailbox.put((observation, capture_time_s)):
            self._observation_waiting.emit()

    @property
    def teach(self) -> object:
        return self._teach

    def shutdown(self, timeout_ms: int = 3000) -> None:
        _end_worker_thread(self, self._thread, timeout_ms)

    # -- worker thread ---------------------------------------------------------------------
    @QtCore.Slot()
    def _on_started(self) -> None:
        from handteach import __version__
        from handteach.core.demo_store import DemoLibrary, now_utc_iso
        from handteach.core.demonstration import DemoInfo
        from handteach.core.robot_profile import load_profile
        from handteach.core.teach import TeachMachine

        self._library = DemoLibrary(self._library_dir)  # type: ignore[arg-type]
        library = self._library

        def make_info() -> DemoInfo:
            profile = load_profile(self.robot)
            calibration: dict[str, object] = {"name": self.calibration_name}
            if self.seed_b_config is not None:
                from handteach.core.calibration import seed_b_to_json

                calibration["seed_b"] = seed_b_to_json(self.seed_b_config)  # type: ignore[arg-type]
            if self.workspace is not None:
                calibration["workspace"] = self.workspace.to_dict()  # type: ignore[attr-defined]
            return DemoInfo(profile.name, profile.arm_joints, __version__, now_utc_iso(), self._source_name,
                            {"name": self.mapping_name}, calibration)

        def make_recorder(info: DemoInfo, on_error: Callable[[str], None]) -> object:
            return library.create_writer(info, on_error=on_error)  # type: ignore[attr-defined]

        self._watchdog_timer = QtCore.QTimer(self)
        self._watchdog_timer.setInterval(40)   # with the loop's 80 ms timeout: a hold within ~120 ms
        self._watchdog_timer.timeout.connect(self._watchdog)
        self._watchdog_timer.start()
        teach = TeachMachine(make_info, make_recorder)  # type: ignore[arg-type]
        teach.add_listener(self._on_teach_snapshot)
        self._teach = teach
        self.teach_changed.emit(teach.snapshot())
        self._refresh()

    @QtCore.Slot()
    def _shutdown_in_thread(self) -> None:
        if self._watchdog_timer is not None:
            self._watchdog_timer.stop()
        self._live = None
        teach = self._teach
        if teach is not None:
            teach.shutdown()  # type: ignore[attr-defined]
            teach.wait_playback(2.0)  # type: ignore[attr-defined]
            # a recording ended by the close must reach the disk whole (bounded: a dead disk
            # must not keep the window open for ever)
            teach.wait_recorder_closed(3.0)  # type: ignore[attr-defined]
        self._device = None

    def _on_teach_snapshot(self, snapshot: object) -> None:
        # may come from the playback thread; a signal is safe from any thread
        from handteach.core.teach import TeachState

        self.teach_changed.emit(snapshot)
        state = getattr(snapshot, "state", None)
        ended_recording = self._last_teach_state is TeachState.RECORDING and state is not TeachState.RECORDING
        self._last_teach_state = state
        if ended_recording:
            teach = self._teach

            def refresh_when_written() -> None:
                # list the new file once its writer has finished it, not half-written
                waiter = getattr(teach, "wait_recorder_closed", None)
                if waiter is not None:
                    waiter(10.0)
                self.request_refresh.emit()   # queued back onto the worker thread

            threading.Thread(target=refresh_when_written, name="demo-writer-wait", daemon=True).start()

    @QtCore.Slot(str)
    def _set_source_name(self, name: str) -> None:
        self._source_name = name
        self._disarm()   # a new hand (or camera) must take the activation pose before it drives the arm

    def _disarm(self) -> None:
        """Hold the arm and keep it still until the hand leaves the activation pose and takes it again."""
        live = self._live
        if live is not None:
            try:
                live.disarm()  # type: ignore[attr-defined]
            except Exception as exc:
                self.message.emit("error", f"live control: {exc}")
        self._control_active = False
        self._paused = live is not None and not bool(getattr(live, "armed", True))
        self._publish_status(None)

    @QtCore.Slot(bool)
    def _set_live_enabled(self, enabled: bool) -> None:
        self._suspended = not enabled
        self._disarm()

    @QtCore.Slot(str)
    def _set_mapping(self, name: str) -> None:
        if name == self.mapping_name:
            return
        self.mapping_name = name
        self._rebuild_live()

    @QtCore.Slot(object)
    def _set_calibration(self, calibration: object) -> None:
        """A calibration profile (or its name, read here: disk work) for both mappings."""
        from handteach.core.calibration import CalibrationProfile, load_profile_named

        name = ""
        if isinstance(calibration, str) and calibration:
            try:
                calibration = load_profile_named(calibration)
            except Exception as exc:
                self.calibration_changed.emit("", f"calibration '{calibration}' not loaded: {exc}")
                return
        if isinstance(calibration, CalibrationProfile):
            self.seed_b_config, self.workspace, name = calibration.seed_b, calibration.workspace, calibration.name
        else:
            self.seed_b_config, self.workspace = None, None
        self.calibration_name = name
        self.calibration_changed.emit(name, "")
        self._rebuild_live()

    def _rebuild_live(self) -> None:
        if self._live is not None:
            try:
                self._live.hold()  # type: ignore[attr-defined]
            except Exception:
                pass
        self._live = self._make_live_control(self._device) if self._device is not None else None
        self._disarm()   # the new loop must not head for a hand that was already in the pose

    @QtCore.Slot(object)
    def _set_device(self, device: object) -> None:
        from handteach.core.playback import Player

        teach = self._teach
        if teach is None:
            return
        if device is None:
            live = self._live
            self._live = None
            if live is not None:
                try:
                    live.hold()  # type: ignore[attr-defined]
                except Exception:
                    pass  # the device may already be gone; nothing more is sent to it
            teach.shutdown()  # type: ignore[attr-defined]
            teach.wait_playback(2.0)  # type: ignore[attr-defined]
            teach.player = None  # type: ignore[attr-defined]
            self._device = None
            self._control_active = False
            self._publish_status(None)
            self.device_detached.emit()   # the device worker may disconnect it now
            return
        assert isinstance(device, Device)
        self._device = device
        self.robot = device.profile.name
        teach.player = Player(device)  # type: ignore[attr-defined]
        self._model = None
        self._live = self._make_live_control(device)
        self._disarm()

    def _make_live_control(self, device: Device) -> object:
        """The live loop for this arm, or None where no mapping fits it (said in a message)."""
        from handteach.core.live_control import LiveController

        mapping = self._make_mapping(device)
        if mapping is None:
            return None
        try:
            live = LiveController(device, mapping)
        except Exception as exc:
            self.message.emit("error", f"live control unavailable: {exc}")
            return None
        live.add_observer(self._on_live_command)
        return live

    def _make_mapping(self, device: Device) -> object:
        from handteach.core.joint_mapping import SeedBMapping

        profile = device.profile
        if self.mapping_name == "joint":
            if profile.dof == 4:
                return SeedBMapping(self.seed_b_config, profile)
            # the Seed-B gestures drive a 4-joint arm only: any other arm gets the Cartesian mapping
            self.mapping_name = "cartesian"
            self.mapping_changed.emit("cartesian")
            self.message.emit("info", f"the joint (Seed-B) mapping drives a 4-joint arm like the PX100; "
                                      f"switched to the Cartesian mapping for the {profile.display_name}")
        if self.mapping_name == "cartesian":
            try:
                from handteach.core.retarget.mapping import CartesianMapping

                return CartesianMapping(profile, scene=getattr(device, "scene", None),
                                        transform=self.workspace)  # type: ignore[arg-type]
            except Exception as exc:
                self.message.emit("error", f"the Cartesian mapping cannot start: {exc}")
                return None
        self.message.emit("info", f"unknown mapping '{self.mapping_name}'")
        return None

    def _on_live_command(self, event: object) -> None:
        """Live-loop observer (this thread): the teach machine records what was sent."""
        from handteach.core.mapping import ArmCommand

        teach = self._teach
        q = np.asarray(event.q_rad, dtype=float)  # type: ignore[attr-defined]
        self._commanded_q = q
        self._latency_ms = 1000.0 * float(event.latency_s)  # type: ignore[attr-defined]
        if teach is not None:
            teach.on_command(ArmCommand(q, bool(event.gripper_closed), None,  # type: ignore[attr-defined]
                                        float(event.capture_time_s)))  # type: ignore[attr-defined]

    @QtCore.Slot(str)
    def _press(self, key: str) -> None:
        teach = self._teach
        if teach is None:
            return
        live = self._live
        if key.lower() in ("stop", "space", "esc"):
            # STOP, whatever the teach state: the arm stays still until the hand re-takes the pose
            self._disarm()
        elif live is not None and key.lower() == "p":
            # the hand lets go of the arm before a playback takes it
            try:
                live.hold()  # type: ignore[attr-defined]
            except Exception:
                pass
        result = teach.press(key)  # type: ignore[attr-defined]
        if not result.accepted:
            self.message.emit("info", result.reason)

    @QtCore.Slot(str)
    def _select(self, name: str) -> None:
        teach = self._teach
        if teach is None:
            return
        if not name:
            teach.select(None)  # type: ignore[attr-defined]
            self.path_ready.emit(None)
            return
        try:
            demo = self._library.load(name)  # type: ignore[attr-defined]
        except Exception as exc:
            self.message.emit("error", f"cannot open '{name}': {exc}")
            return
        result = teach.select(demo, name)  # type: ignore[attr-defined]
        if not result.accepted:
            self.message.emit("info", result.reason)
        self.path_ready.emit(self._ee_path(demo))

    def _ee_path(self, demo: object) -> FloatArray | None:
        from handteach.core.kinematics import RobotModel
        from handteach.core.robot_profile import load_profile

        steps = getattr(demo, "steps", [])
        info = getattr(demo, "info", None)
        if not steps or info is None:
            return None
        try:
            if self._model is None or self._model.profile.name != info.robot:  # type: ignore[attr-defined]
                self._model = RobotModel(load_profile(info.robot))
            model = self._model
            return np.array([model.frame_position(s.q_rad) for s in steps])  # type: ignore[attr-defined]
        except Exception:
            return None  # a demonstration of an unknown arm has no path to draw

    @QtCore.Slot(str, str)
    def _rename(self, old: str, new: str) -> None:
        try:
            target = self._library.rename(old, new)  # type: ignore[attr-defined]
        except Exception as exc:
            self.message.emit("error", str(exc))
            return
        self.message.emit("info", f"renamed '{old}' to '{target.stem}'")
        self._refresh(select=target.stem)

    @QtCore.Slot(str)
    def _delete(self, name: str) -> None:
        try:
            self._library.delete(name)  # type: ignore[attr-defined]
        except Exception as exc:
            self.message.emit("error", str(exc))
            return
        teach = self._teach
        if teach is not None and teach.snapshot().selected == name:  # type: ignore[attr-defined]
            teach.select(None)  # type: ignore[attr-defined]
            self.path_ready.emit(None)
        self.message.emit("info", f"deleted '{name}'")
        self._refresh()

    @QtCore.Slot()
    def _refresh(self, select: str | None = None) -> None:
        try:
            entries = self._library.entries()  # type: ignore[attr-defined]
        except Exception as exc:
            self.message.emit("error", f"cannot list the demonstrations: {exc}")
            return
        teach = self._teach
        if select is None and teach is not None:
            select = teach.snapshot().selected  # type: ignore[attr-defined]
        self.demos_listed.emit(entries, select)

    @QtCore.Slot()
    def _drain_observation(self) -> None:
        has, value = self._mailbox.take()
        if not has:
            return
        observation, capture_time_s = value  # type: ignore[misc]
        self._hand_found = observation is not None and observation.is_valid()
        teach = self._teach
        if self._hand_found and teach is not None:
            teach.on_observation(observation)  # type: ignore[attr-defined]
        ghost = self._live_step(observation)
        self._publish_status(ghost)

    def _status(self, ghost: dict[str, FloatArray] | None) -> ControlStatus:
        q = self._commanded_q if ghost is not None else None
        grasp = None
        mapping = getattr(self._live, "mapping", None)
        recommendation = getattr(mapping, "last_recommendation", None)
        if recommendation is not None and self._control_active:
            grasp = np.asarray(recommendation.candidate.center_m, dtype=float)
        return ControlStatus(self._hand_found, self._control_active, self.mapping_name, ghost, q, grasp,
                             self._latency_ms, self._paused, self._suspended)

    def _live_step(self, observation: HandObservation | None) -> dict[str, FloatArray] | None:
        """Map the hand onto the arm and send the command; the ghost of what was commanded."""
        from handteach.core.teach import TeachState

        live = self._live
        teach = self._teach
        playing = teach is not None and teach.state is TeachState.PLAYING  # type: ignore[attr-defined]
        if playing:
            self._was_playing = True
        elif self._was_playing:
            # a playback stopped or ended: the hand, still in the pose, must not snatch the arm
            self._was_playing = False
            self._disarm()
        if live is None or playing or self._suspended:
            self._control_active = False
            self._paused = live is not None and self._suspended
            return None
        self._commanded_q = None
        try:
            result = live.step(observation)  # type: ignore[attr-defined]
        except Exception as exc:  # a device fault mid-step: report, keep the thread alive
            self.message.emit("error", f"live control: {exc}")
            self._control_active = False
            return None
        self._control_active = result.status == "sent"
        self._paused = result.status == "disarmed"
        if self._commanded_q is None:
            return None
        return self._ghost_poses(self._commanded_q)

    def _ghost_poses(self, q_rad: FloatArray) -> dict[str, FloatArray] | None:
        from handteach.core.kinematics import RobotModel

        device = self._device
        if device is None:
            return None
        now = time.monotonic()
        if now - self._last_ghost_s < self._status_interval_s:
            return self._last_ghost
        try:
            if self._ghost_model is None or self._ghost_model.profile.name != device.profile.name:  # type: ignore[attr-defined]
                self._ghost_model = RobotModel(device.profile)
            model = self._ghost_model
            self._last_ghost = {name: model.frame_pose(q_rad, name)  # type: ignore[attr-defined]
                                for name in model.frame_names()}  # type: ignore[attr-defined]
        except Exception:
            self._last_ghost = None
        self._last_ghost_s = now
        return self._last_ghost

    @QtCore.Slot()
    def _watchdog(self) -> None:
        """Hold the arm when observations stop coming (a frozen camera, a stopped source)."""
        live = self._live
        if live is not None:
            try:
                if live.watchdog():  # type: ignore[attr-defined]
                    self._control_active = False
                    self._publish_status(None)
            except Exception as exc:
                self.message.emit("error", f"live control: {exc}")

    def _publish_status(self, ghost: dict[str, FloatArray] | None) -> None:
        now = time.monotonic()
        status = self._status(ghost)
        changed = self._last_status is None or (
            status.hand_found, status.control_active, status.paused, status.suspended, status.mapping) != (
            self._last_status.hand_found, self._last_status.control_active, self._last_status.paused,
            self._last_status.suspended, self._last_status.mapping)
        if changed or now - self._last_status_s >= self._status_interval_s:
            self._last_status_s = now
            self._last_status = status
            self.status_changed.emit(status)
