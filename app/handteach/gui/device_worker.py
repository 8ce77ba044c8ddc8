"""The device worker owns the arm: connect/disconnect/commands run on its own QThread, and a
timer there polls the arm's state and link poses at ≤ 60 Hz and sends snapshots. It also reads
the scenes each arm may work in (scene files are disk work, kept off the GUI thread)."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore

from handteach.devices.base import Device, DeviceState
from handteach.gui.worker_thread import MAX_SIGNAL_HZ, end_worker_thread

FloatArray = NDArray[np.float64]
# The 3D view follows the arm at 30 Hz: smooth for an arm, and half the software-GL cost
# of 60 Hz on machines without a GPU.
DEVICE_POLL_HZ = 30.0
SCENE_RESET = "the scene's reset"   # who sets the simulated parts out again, to the arm's ArmControl
FIXED_OBJECT_POLL_EVERY = 30   # polls between readings of the scene's fixed parts (about once a second)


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


def make_gui_device(backend: str, robot: str, scene: str | None = None,
                    ros_options: dict[str, object] | None = None) -> Device:
    """The device a GUI session drives (a realtime clock for the simulated arm)."""
    from handteach.robot.profile import load_profile

    profile = load_profile(robot)
    if backend == "sim":
        # in a process of its own: the physics does not hold this process's interpreter lock
        from handteach.devices.sim_process import SimProcessDevice

        return SimProcessDevice(profile, scene=scene)
    from handteach.devices import make_device

    if backend == "ros":
        return make_device(backend, profile, **(ros_options or {}))
    return make_device(backend, profile)


class DeviceWorker(QtCore.QObject):
    """Owns one device on a worker thread. Call its slots through queued signals only."""

    snapshot = QtCore.Signal(object)          # DeviceSnapshot
    connected_changed = QtCore.Signal(bool, str)  # connected, description
    robot_ready = QtCore.Signal(object, object, object)   # profile, link meshes, scene (3D view content)
    message = QtCore.Signal(str, str)         # level ("info" | "error"), text
    connect_finished = QtCore.Signal(bool)    # a request_connect is done: connected, or it failed
    scenes_listed = QtCore.Signal(object)     # {robot: [(scene, description), ...]}, each arm's default first
    # sent by the owner (GUI thread) and run on the worker thread
    request_connect = QtCore.Signal(str, str, object)    # backend, robot, scene or None
    request_disconnect = QtCore.Signal()
    request_move = QtCore.Signal(object, float)           # q_rad, moving_time_s
    request_home = QtCore.Signal(float)
    request_robot_view = QtCore.Signal(str, object)      # robot, scene: only the 3D content, no device
    request_scenes = QtCore.Signal()                     # answered by scenes_listed
    request_set_out_parts = QtCore.Signal()              # a simulator: the parts back where they were placed

    def __init__(self, poll_hz: float = DEVICE_POLL_HZ) -> None:
        super().__init__()
        self._poll_interval_ms = int(round(1000.0 / min(poll_hz, MAX_SIGNAL_HZ)))
        self._device: Device | None = None
        self._device_lock = threading.Lock()
        self._ros_options: dict[str, object] = {}
        self._timer: QtCore.QTimer | None = None
        self._latency_ms: float | None = None
        self._movable_objects: list[str] = []
        self._fixed_objects: list[str] = []
        self._polls = 0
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
        self.request_scenes.connect(self._list_scenes)
        self.request_set_out_parts.connect(self._set_out_parts)
        self._meshes: dict[str, list] = {}
        self._thread.start()

    # -- thread-safe accessors (any thread) -----------------------------------------------
    @property
    def device(self) -> Device | None:
        with self._device_lock:
            return self._device

    def set_ros_options(self, options: dict[str, object]) -> None:
        """Master URI and robot name for the next ROS connect (from the GUI thread)."""
        with self._device_lock:
            self._ros_options = dict(options)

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
        end_worker_thread(self, self._thread, timeout_ms)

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

    @QtCore.Slot()
    def _list_scenes(self) -> None:
        from handteach.robot.profile import available_robots, load_profile
        from handteach.robot.scene import scenes_for_robot

        catalog: dict[str, list[tuple[str, str]]] = {}
        for robot in available_robots():
            try:
                profile = load_profile(robot)
            except Exception:
                continue   # a broken profile folder: the panel marks it, it has no scenes
            catalog[robot] = [(name, scene.description)
                              for name, scene in scenes_for_robot(robot, profile.default_scene).items()]
        self.scenes_listed.emit(catalog)

    @QtCore.Slot(str, str, object)
    def _connect(self, backend: str, robot: str, scene: object) -> None:
        self._disconnect()
        try:
            with self._device_lock:
                ros_options = dict(self._ros_options)
            device = make_gui_device(backend, robot, self._usable_scene(scene), ros_options)
            device.connect()
        except Exception as exc:
            self.message.emit("error", f"could not connect the {backend} arm '{robot}': {exc}")
            self.connected_changed.emit(False, "")
            self.connect_finished.emit(False)
            return
        with self._device_lock:
            self._device = device
        scene_obj = getattr(device, "scene", None)
        self._emit_robot(device.profile, scene_obj)
        self._movable_objects = [o.name for o in scene_obj.objects if o.mass_kg > 0] if scene_obj else []
        # fixed parts move only when the scene is set anew (a platform placed elsewhere): read now and then
        self._fixed_objects = ([o.name for o in scene_obj.objects if o.mass_kg <= 0]
                               if scene_obj is not None and hasattr(device, "object_pose") else [])
        self._polls = 0
        if self._timer is not None:
            self._timer.start()
        self.connected_changed.emit(True, f"{backend}: {device.profile.display_name}")
        where = f" in the {device.scene_name} scene" if device.scene_name else ""
        self.message.emit("info", f"connected to the {backend} {device.profile.display_name}{where}")
        self.connect_finished.emit(True)

    def _usable_scene(self, scene: object) -> str | None:
        """A scene name that still loads, else None (the arm's default scene, and a word why)."""
        from handteach.robot.scene import available_scenes

        if not isinstance(scene, str) or not scene:
            return None
        if scene not in available_scenes():
            self.message.emit("info", f"there is no scene '{scene}' any more: the arm's default scene instead")
            return None
        return scene

    def _emit_robot(self, profile: object, scene: object) -> None:
        """Link meshes for the 3D view, read here: OBJ files are disk work."""
        from handteach.robot.meshes import VIEW_FACES_PER_LINK, load_link_meshes

        name = getattr(profile, "name", "")
        if name not in self._meshes:
            try:
                self._meshes[name] = load_link_meshes(profile.urdf_path, profile.package_dir, VIEW_FACES_PER_LINK)  # type: ignore[attr-defined]
            except Exception as exc:
                self.message.emit("error", f"cannot draw the arm: {exc}")
                self._meshes[name] = []
        self.robot_ready.emit(profile, self._meshes[name], scene)

    @QtCore.Slot(str, object)
    def _load_robot(self, robot: str, scene: object) -> None:
        from handteach.robot.profile import load_profile
        from handteach.robot.scene import load_scene

        try:
            profile = load_profile(robot)
            scene_obj = (scene if not isinstance(scene, str | type(None))
                         else load_scene(self._usable_scene(scene) or profile.default_scene))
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

    @QtCore.Slot()
    def _set_out_parts(self) -> None:
        """A simulator's movable parts go back where they were placed (the scene, then every placement
        from the device panel), as a replay puts them back: the demo hand's act picks them from there
        each run. Never while a replay or a program owns the arm; a part the arm stands in the way of
        stays where it is."""
        device = self.device
        placed = getattr(device, "placed_object_poses", None)
        if device is None or not device.simulated or not device.connected or not callable(placed):
            return
        try:
            with device.arm_control.commanding(SCENE_RESET) as allowed:
                if allowed:
                    device.restore_objects(placed())
        except Exception as exc:   # a simulator that ended meanwhile: its own error says so
            self.message.emit("error", f"could not set the parts out again: {exc}")

    @QtCore.Slot(float)
    def _home(self, moving_time_s: float) -> None:
        device = self.device
        if device is not None:
            self._move(device.profile.home_rad, moving_time_s)

    def _fk_poses(self, device: Device, state: DeviceState) -> dict[str, FloatArray]:
        """Link poses from the joint state, for backends without a simulator (null, real arms)."""
        from handteach.robot.kinematics import RobotModel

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
            self._polls += 1
            fixed = self._fixed_objects if self._polls % FIXED_OBJECT_POLL_EVERY == 1 else []
            for name in [*self._movable_objects, *fixed]:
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
