"""The control worker: teach state machine, demonstration library and live control on one thread."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore

from handteach.devices.base import Device
from handteach.gui.worker_thread import MAX_SIGNAL_HZ, LatestValue, end_worker_thread
from handteach.hand.landmarks import HandObservation

FloatArray = NDArray[np.float64]
REHEARSAL_GHOST_HZ = 30.0   # the rehearsal's ghost reaches the GUI thread at most this often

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
    grasp_mode: str | None = None      # approach | grasp | transport | release (Cartesian mapping in a scene)
    grasp_margin: float | None = None  # the GWS margin during transport, where the retargeter has one
    grasp_object: str | None = None    # the object the operator goes for, or holds
    grasp_reason: str = ""             # why the mode last changed (a failed grasp says why)
    grasp_feasible: bool = False       # F(q): the open fingers are around that object now


class ControlWorker(QtCore.QObject):
    """Teach state machine, demonstration library and live control on one worker thread.

    Keys, selections and library changes arrive as queued signals; observations arrive from
    the tracking thread through a one-slot mailbox, so a slow step drops old hands instead
    of queueing them. Playback runs on the teach machine's own thread.
    """

    teach_changed = QtCore.Signal(object)         # TeachSnapshot
    demos_listed = QtCore.Signal(object, object)   # list[DemoEntry], name to select or None
    path_ready = QtCore.Signal(object)             # (n, 3) end-effector path [m] or None
    figures_ready = QtCore.Signal(object)          # DemoFigures of the selected demonstration, or None
    status_changed = QtCore.Signal(object)         # ControlStatus
    message = QtCore.Signal(str, str)              # level, text
    live_ready = QtCore.Signal()                   # a new arm's live loop is set up (and disarmed)
    # requests (queued onto the worker thread)
    request_key = QtCore.Signal(str)
    request_select = QtCore.Signal(str)
    request_rename = QtCore.Signal(str, str)
    request_delete = QtCore.Signal(str)
    request_refresh = QtCore.Signal()
    request_review = QtCore.Signal(str, object, object, str)   # name, tag or None, (start, end) s or None, note
    request_delete_last = QtCore.Signal()
    request_speed = QtCore.Signal(float)           # replay speed scale for P and L, 0.1–1.0
    request_preview = QtCore.Signal(int)           # step index of the selected demonstration, for the ghost
    episode_loaded = QtCore.Signal(object, object, object, object, str)  # name, step times, tag, trim_s, note
    # time, per-stage durations [s]: a command's first three stages when it is sent, its "state"
    # stage when the joints show it
    latency_sample = QtCore.Signal(float, object)
    preview_ready = QtCore.Signal(object)          # link poses of the step under the review cursor
    rehearsal_ghost = QtCore.Signal(object)        # link poses of the rehearsing twin (≤ 30 Hz), None at its end
    preflight_marker = QtCore.Signal(object)       # (position [m], why) of a refused step, or None
    request_device = QtCore.Signal(object)         # Device or None
    request_source_name = QtCore.Signal(str)
    request_source_rate = QtCore.Signal(float)     # the source's nominal frame rate [Hz]; 0: it has none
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
        self._source_rate_hz: float | None = None   # the running source's nominal frame rate
        self._teach: object = None
        self._library: object = None
        self._live: object = None
        self._modes: object = None           # the grasp mode machine (Cartesian mapping in a scene)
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
        # the rehearsal's ghost: its own model (it runs on the playback thread), wall-clock throttled
        self._rehearsal_model: object = None
        self._rehearsal_ghost_s = 0.0
        self._rehearsal_interval_s = max(self._status_interval_s, 1.0 / REHEARSAL_GHOST_HZ)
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
        self.request_review.connect(self._review)
        self.request_delete_last.connect(self._delete_last)
        self.request_preview.connect(self._preview)
        self.request_speed.connect(self._set_speed)
        self.request_device.connect(self._set_device)
        self.request_source_name.connect(self._set_source_name)
        self.request_source_rate.connect(self._set_source_rate)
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
        end_worker_thread(self, self._thread, timeout_ms)

    # -- worker thread ---------------------------------------------------------------------
    @QtCore.Slot()
    def _on_started(self) -> None:
        from handteach import __version__
        from handteach.robot.profile import load_profile
        from handteach.teach.demonstration import DemoInfo
        from handteach.teach.machine import TeachMachine
        from handteach.teach.store import DemoLibrary, now_utc_iso

        self._library = DemoLibrary(self._library_dir)  # type: ignore[arg-type]
        library = self._library

        def make_info() -> DemoInfo:
            profile = load_profile(self.robot)
            calibration: dict[str, object] = {"name": self.calibration_name}
            if self.seed_b_config is not None:
                from handteach.mapping.calibration import seed_b_to_json

                calibration["seed_b"] = seed_b_to_json(self.seed_b_config)  # type: ignore[arg-type]
            if self.workspace is not None:
                calibration["workspace"] = self.workspace.to_dict()  # type: ignore[attr-defined]
            scene = self._device.scene_name if isinstance(self._device, Device) else ""
            return DemoInfo(profile.name, profile.arm_joints, __version__, now_utc_iso(), self._source_name,
                            {"name": self.mapping_name}, calibration, scene, nominal_rate_hz=self._nominal_rate_hz())

        def make_recorder(info: DemoInfo, on_error: Callable[[str], None]) -> object:
            return library.create_writer(info, on_error=on_error)  # type: ignore[attr-defined]

        self._watchdog_timer = QtCore.QTimer(self)
        self._watchdog_timer.setInterval(40)   # with the loop's 80 ms timeout: a hold within ~120 ms
        self._watchdog_timer.timeout.connect(self._watchdog)
        self._watchdog_timer.start()
        teach = TeachMachine(make_info, make_recorder, mode_source=self._grasp_mode_now)  # type: ignore[arg-type]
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
        from handteach.teach.machine import TeachState

        self.teach_changed.emit(snapshot)
        state = getattr(snapshot, "state", None)
        ended_recording = self._last_teach_state is TeachState.RECORDING and state is not TeachState.RECORDING
        if state is TeachState.PLAYING and self._last_teach_state is not TeachState.PLAYING:
            self.preflight_marker.emit(None)
        elif self._last_teach_state is TeachState.PLAYING and state is not TeachState.PLAYING:
            self._mark_refused_step()
            self._log_replay(getattr(snapshot, "selected", None))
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

    def _on_rehearsal_pose(self, q_rad: FloatArray | None) -> None:
        """A pose of the rehearsing twin (the playback thread): the ghost, at a capped rate."""
        if q_rad is None:
            self._rehearsal_ghost_s = 0.0
            self.rehearsal_ghost.emit(None)
            return
        now = time.monotonic()
        if now - self._rehearsal_ghost_s < self._rehearsal_interval_s:
            return
        device = self._device
        if device is None:
            return
        try:
            from handteach.robot.kinematics import RobotModel

            model = self._rehearsal_model
            if model is None or model.profile.name != device.profile.name:  # type: ignore[attr-defined]
                model = self._rehearsal_model = RobotModel(device.profile)
            poses = {name: model.frame_pose(q_rad, name)  # type: ignore[attr-defined]
                     for name in model.frame_names()}  # type: ignore[attr-defined]
        except Exception:
            return   # no kinematic model of this arm: the rehearsal runs unseen
        self._rehearsal_ghost_s = time.monotonic()   # the emission's time: the cap holds between signals
        self.rehearsal_ghost.emit(poses)

    def _log_replay(self, name: str | None) -> None:
        """Keep the outcome (a refusal, a drift stop and its reason) beside the recording."""
        teach = self._teach
        result = getattr(teach, "last_result", None)
        if name is None or result is None:
            return
        drift = getattr(result, "drift", None)
        report = getattr(result, "preflight", None)
        device = self._device
        record = {"kind": "replay", "robot": getattr(getattr(device, "profile", None), "name", None),
                  "device": getattr(device, "name", None), "ok": bool(result.ok), "failed": result.failed,
                  "stopped": bool(result.stopped), "drift": drift.to_json() if drift is not None else None,
                  "preflight": report.to_json() if report is not None else None}
        try:
            self._library.record_replay(name, record)  # type: ignore[attr-defined]
        except Exception:
            pass   # a read-only library: the outcome is still shown

    def _mark_refused_step(self) -> None:
        """A refused preflight: the offending step's gripper position, for a marker on the path."""
        from handteach.robot.kinematics import RobotModel

        teach = self._teach
        result = getattr(teach, "last_result", None)
        report = getattr(result, "preflight", None)
        first = getattr(report, "first", None)
        demo = getattr(teach, "selected", None)
        if first is None or demo is None or not 0 <= first.step < len(demo.steps):
            return
        try:
            # its own model: this may run on the playback thread while the worker uses self._model
            device = self._device
            if device is None:
                return
            model = RobotModel(device.profile)
            position = model.frame_position(demo.steps[first.step].q_rad)
        except Exception:
            return
        self.preflight_marker.emit((np.asarray(position, dtype=float), first.message()))

    def _nominal_rate_hz(self) -> float:
        """What a recording promises: the source's frame rate, or the live loop's own rate without one."""
        if self._source_rate_hz is not None:
            return self._source_rate_hz
        from handteach.teach.live import LiveControlConfig

        config = getattr(self._live, "config", None) or LiveControlConfig()
        return 1.0 / float(config.nominal_dt_s)

    @QtCore.Slot(float)
    def _set_source_rate(self, rate_hz: float) -> None:
        self._source_rate_hz = float(rate_hz) if rate_hz > 0 else None

    @QtCore.Slot(str)
    def _set_source_name(self, name: str) -> None:
        if name != self._source_name:
            self._source_rate_hz = None    # a new source: its rate comes once it has opened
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
        from handteach.mapping.calibration import CalibrationProfile, load_profile_named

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
        from handteach.teach.playback import Player
        from handteach.teach.step_probe import device_probe

        teach = self._teach
        if teach is None:
            return
        if device is None:
            live = self._live
            self._live = None
            self._modes = None
            if live is not None:
                try:
                    live.hold()  # type: ignore[attr-defined]
                except Exception:
                    pass  # the device may already be gone; nothing more is sent to it
            teach.shutdown()  # type: ignore[attr-defined]
            teach.wait_playback(2.0)  # type: ignore[attr-defined]
            teach.player = None  # type: ignore[attr-defined]
            teach.probe = None  # type: ignore[attr-defined]
            self._device = None
            self._control_active = False
            self._publish_status(None)
            self.device_detached.emit()   # the device worker may disconnect it now
            return
        assert isinstance(device, Device)
        self._device = device
        self.robot = device.profile.name
        from handteach.teach.playback import PlaybackOptions

        # a new arm keeps the operator's replay speed
        player = Player(device, PlaybackOptions(speed_scale=getattr(self, "_speed_scale", 1.0)))
        player.rehearsal_observer = self._on_rehearsal_pose
        teach.player = player  # type: ignore[attr-defined]
        teach.probe = device_probe(device)  # type: ignore[attr-defined]
        self._model = None
        self._live = self._make_live_control(device)
        self._disarm()
        if self._live is not None:
            self.live_ready.emit()

    def _make_live_control(self, device: Device) -> object:
        """The live loop for this arm, or None where no mapping fits it (said in a message)."""
        from handteach.teach.live import LiveController

        mapping = self._make_mapping(device)
        if mapping is None:
            return None
        try:
            live = LiveController(device, mapping)
        except Exception as exc:
            self.message.emit("error", f"live control unavailable: {exc}")
            return None
        self._modes = self._make_modes(device, mapping)
        live.add_observer(self._on_live_command)
        live.add_state_observer(self._on_state_seen)
        return live

    def _make_modes(self, device: Device, mapping: object) -> object:
        """The grasp mode machine where the Cartesian mapping works in a scene with objects."""
        from handteach.teach.modes import ModeMachine

        scene = getattr(mapping, "scene", None)
        if scene is None or not scene.graspables or getattr(mapping, "retargeter", None) is None:
            return None
        # a simulator tells whether the fingers hold the object; a real arm cannot
        sensor = device if hasattr(device, "finger_contacts") and hasattr(device, "object_pose") else None
        return ModeMachine(mapping.robot, scene, mapping.retargeter, sensor)  # type: ignore[attr-defined]

    def _grasp_mode_now(self) -> tuple[str | None, float | None]:
        """For each recorded step: the grasp mode and margin (this thread, after the update)."""
        modes = self._modes
        if modes is None:
            return None, None
        snap = modes.snapshot()  # type: ignore[attr-defined]
        return snap.mode.value, snap.grasp_margin

    def _make_mapping(self, device: Device) -> object:
        from handteach.mapping.seed_b import SeedBMapping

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
                from handteach.mapping.cartesian import CartesianMapping

                return CartesianMapping(profile, scene=getattr(device, "scene", None),
                                        transform=self.workspace)  # type: ignore[arg-type]
            except Exception as exc:
                self.message.emit("error", f"the Cartesian mapping cannot start: {exc}")
                return None
        self.message.emit("info", f"unknown mapping '{self.mapping_name}'")
        return None

    def _on_live_command(self, event: object) -> None:
        """Live-loop observer (this thread): the teach machine records what was sent."""
        teach = self._teach
        q = np.asarray(event.q_rad, dtype=float)  # type: ignore[attr-defined]
        self._commanded_q = q
        modes = self._modes
        if modes is not None:
            try:
                modes.update(q, bool(event.gripper_closed), float(event.capture_time_s),  # type: ignore[attr-defined]
                             getattr(getattr(self._live, "mapping", None), "last_recommendation", None))
            except Exception as exc:  # the grasp modes must not stop the arm's control
                self.message.emit("error", f"grasp modes: {exc}")
        self._latency_ms = 1000.0 * float(event.latency_s)  # type: ignore[attr-defined]
        stages = dict(getattr(event, "stages_s", {}) or {})
        if teach is not None:
            # the live loop's event itself: the step keeps its per-stage latency
            teach.on_command(event)  # type: ignore[attr-defined]
        if stages:
            self.latency_sample.emit(time.monotonic(), stages)

    def _on_state_seen(self, seen: object) -> None:
        """Live-loop state observer (this thread): a command's last stage, for the step and the chart."""
        teach = self._teach
        if teach is not None:
            teach.on_state_seen(seen)  # type: ignore[attr-defined]
        state_s = getattr(seen, "state_s", None)
        if state_s is not None:
            self.latency_sample.emit(time.monotonic(), {"state": float(state_s)})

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
            self.figures_ready.emit(None)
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
        self.figures_ready.emit(self._figures(name, demo))
        self._reviewed_demo = demo
        self._emit_episode(name)

    def _emit_episode(self, name: str) -> None:
        demo = getattr(self, "_reviewed_demo", None)
        try:
            review = self._library.review(name)  # type: ignore[attr-defined]
        except Exception as exc:
            self.message.emit("error", str(exc))
            return
        times = [s.t_s for s in demo.steps] if demo is not None else []
        self.episode_loaded.emit(name, times, review.tag, review.trim_s, review.note)

    @QtCore.Slot(str, object, object, str)
    def _review(self, name: str, tag: object, trim_s: object, note: str) -> None:
        library = self._library
        try:
            library.set_tag(name, tag)  # type: ignore[attr-defined]
            if trim_s is None:
                library.clear_trim(name)  # type: ignore[attr-defined]
            else:
                start, end = trim_s  # type: ignore[misc]
                library.set_trim(name, start, end)  # type: ignore[attr-defined]
            library.set_note(name, note)  # type: ignore[attr-defined]
        except Exception as exc:
            self.message.emit("error", str(exc))
            return
        self.message.emit("info", f"review of '{name}' saved (the recording itself is unchanged)")
        self._refresh(select=name)
        self._emit_episode(name)

    def _forget_selection(self, name: str) -> None:
        """A removed demonstration that was selected: nothing is selected, its path, figures and review go."""
        teach = self._teach
        if teach is not None and teach.snapshot().selected == name:  # type: ignore[attr-defined]
            teach.select(None)  # type: ignore[attr-defined]
            self.path_ready.emit(None)
            self.figures_ready.emit(None)
            self.episode_loaded.emit(None, [], None, None, "")

    @QtCore.Slot()
    def _delete_last(self) -> None:
        try:
            name = self._library.delete_last()  # type: ignore[attr-defined]
        except Exception as exc:
            self.message.emit("error", str(exc))
            return
        self._forget_selection(name)
        self.message.emit("info", f"moved '{name}' to the .deleted folder of the library")
        self._refresh()

    @QtCore.Slot(float)
    def _set_speed(self, scale: float) -> None:
        from dataclasses import replace

        self._speed_scale = float(scale)
        teach = self._teach
        player = getattr(teach, "player", None) if teach is not None else None
        if player is None:
            return
        try:
            player.options = replace(player.options, speed_scale=self._speed_scale)
        except ValueError as exc:
            self.message.emit("error", str(exc))
            return
        self.message.emit("info", f"replays at {self._speed_scale * 100:.0f} % speed")

    @QtCore.Slot(int)
    def _preview(self, index: int) -> None:
        from handteach.robot.kinematics import RobotModel
        from handteach.robot.profile import load_profile

        demo = getattr(self, "_reviewed_demo", None)
        if demo is None or not 0 <= index < len(demo.steps):
            return
        try:
            if self._model is None or self._model.profile.name != demo.info.robot:  # type: ignore[attr-defined]
                self._model = RobotModel(load_profile(demo.info.robot))
            model = self._model
            q = demo.steps[index].q_rad
            poses = {n: model.frame_pose(q, n) for n in model.frame_names()}  # type: ignore[attr-defined]
        except Exception:
            return   # a recording of an unknown arm has no pose to show
        self.preview_ready.emit(poses)

    def _figures(self, name: str, demo: object) -> object:
        """The panel's figures, computed here (forward kinematics of every step is no GUI work)."""
        from handteach.robot.scene import load_scene
        from handteach.teach.demo_figures import compute_figures

        if self._model is None:
            return None   # _ee_path could not make a model of this arm
        info = getattr(demo, "info", None)
        try:
            scene_name = getattr(info, "scene", "") or self._model.profile.default_scene  # type: ignore[attr-defined]
            try:
                scene = load_scene(scene_name)
            except (FileNotFoundError, ValueError):
                scene = None
            return compute_figures(name, demo, self._model, scene)  # type: ignore[arg-type]
        except Exception:
            return None

    def _ee_path(self, demo: object) -> FloatArray | None:
        from handteach.robot.kinematics import RobotModel
        from handteach.robot.profile import load_profile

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
        self._forget_selection(name)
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
        mode = self._modes.snapshot() if self._modes is not None else None  # type: ignore[attr-defined]
        return ControlStatus(self._hand_found, self._control_active, self.mapping_name, ghost, q, grasp,
                             self._latency_ms, self._paused, self._suspended,
                             None if mode is None else mode.mode.value, None if mode is None else mode.grasp_margin,
                             None if mode is None else mode.target_object, "" if mode is None else mode.reason,
                             mode is not None and mode.feasible)

    def _live_step(self, observation: HandObservation | None) -> dict[str, FloatArray] | None:
        """Map the hand onto the arm and send the command; the ghost of what was commanded."""
        from handteach.teach.machine import TeachState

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
        from handteach.robot.kinematics import RobotModel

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
            status.hand_found, status.control_active, status.paused, status.suspended, status.mapping,
            status.grasp_mode) != (
            self._last_status.hand_found, self._last_status.control_active, self._last_status.paused,
            self._last_status.suspended, self._last_status.mapping, self._last_status.grasp_mode)
        if changed or now - self._last_status_s >= self._status_interval_s:
            self._last_status_s = now
            self._last_status = status
            self.status_changed.emit(status)
