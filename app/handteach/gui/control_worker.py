"""The control worker: teach state machine, demonstration library and live control on one thread.

The worker is the one QObject the window talks to on the control thread; each concern has its
own module: the live loop (``live_session``), the library (``demo_catalog``, with the paths and
figures of ``demo_views``) and the replays (``replay_session``)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, cast

from PySide6 import QtCore

from handteach.devices.base import Device
from handteach.gui.demo_catalog import DemoCatalog
from handteach.gui.demo_views import DemoViews
from handteach.gui.live_session import ControlStatus, LiveSession
from handteach.gui.replay_session import REHEARSAL_GHOST_HZ, ReplaySession
from handteach.gui.worker_thread import MAX_SIGNAL_HZ, LatestValue, end_worker_thread
from handteach.hand.landmarks import HandObservation

if TYPE_CHECKING:
    from handteach.mapping.calibration import CalibrationProfile
    from handteach.mapping.seed_b import SeedBConfig
    from handteach.mapping.workspace import WorkspaceTransform
    from handteach.teach.demonstration import DemoInfo
    from handteach.teach.live import LiveController
    from handteach.teach.machine import Recorder, TeachMachine, TeachSnapshot, TeachState
    from handteach.teach.store import DemoLibrary

__all__ = ["REHEARSAL_GHOST_HZ", "ControlStatus", "ControlWorker"]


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
    gesture_fired = QtCore.Signal(object)          # GestureEvent: a gesture held long enough (hand.gesture_hold)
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
    request_timing = QtCore.Signal(str)            # replay pace for P and L: recorded | fixed (Seed B's 0.6 s a step)
    request_adapt = QtCore.Signal(bool)            # P adapts to where the objects are now (False: as recorded)
    # the path P would take now where it is adapted ((n, 3) [m], base frame) or None, and how P plays
    adapted_path_ready = QtCore.Signal(object, str)
    _observation_waiting = QtCore.Signal()
    _plan_wanted = QtCore.Signal()                 # (queued) show how P would play the selection now

    def __init__(self, robot: str = "px100", library_dir: Path | None = None, mapping: str = "joint",
                 status_hz: float = 30.0) -> None:
        super().__init__()
        self.robot = robot
        self._library_dir = library_dir
        self._status_interval_s = 1.0 / min(status_hz, MAX_SIGNAL_HZ)
        self._mailbox = LatestValue()
        self._device: Device | None = None
        self.live_session = LiveSession(mapping, status_hz, message=self.message, status_changed=self.status_changed,
                                        latency_sample=self.latency_sample, mapping_changed=self.mapping_changed,
                                        calibration_changed=self.calibration_changed,
                                        gesture_fired=self.gesture_fired)
        self.views = DemoViews()
        # made on the control thread once it runs (the library's folder is disk work)
        self._teach: TeachMachine | None = None
        self._library: DemoLibrary | None = None
        self.catalog: DemoCatalog | None = None
        self.replays: ReplaySession | None = None
        self._last_teach_state: TeachState | None = None
        self._watchdog_timer: QtCore.QTimer | None = None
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
        self.request_timing.connect(self._set_timing)
        self.request_adapt.connect(self._set_adapt)
        self._observation_waiting.connect(self._drain_observation)
        # queued even from this thread: the selection's path and figures go out before the adaptation
        self._plan_wanted.connect(self._show_plan, QtCore.Qt.ConnectionType.QueuedConnection)
        self._thread.start()

    # -- any thread ------------------------------------------------------------------------
    def submit_observation(self, observation: HandObservation | None, capture_time_s: float) -> None:
        """The tracking worker's sink: keep the newest hand, wake the worker if it sleeps."""
        if self._mailbox.put((observation, capture_time_s)):
            self._observation_waiting.emit()

    @property
    def teach(self) -> TeachMachine | None:
        return self._teach

    @property
    def mapping_name(self) -> str:
        return self.live_session.mapping_name

    @property
    def calibration_name(self) -> str:
        return self.live_session.calibration_name

    @property
    def seed_b_config(self) -> SeedBConfig | None:
        return self.live_session.seed_b_config

    @property
    def workspace(self) -> WorkspaceTransform | None:
        return self.live_session.workspace

    @property
    def _live(self) -> LiveController | None:
        return self.live_session.live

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

        library = DemoLibrary(self._library_dir)
        self._library = library
        live = self.live_session

        def make_info() -> DemoInfo:
            profile = load_profile(self.robot)
            scene = self._device.scene_name if isinstance(self._device, Device) else ""
            return DemoInfo(profile.name, profile.arm_joints, __version__, now_utc_iso(), live.source_name,
                            {"name": live.mapping_name}, live.calibration_json(), scene,
                            nominal_rate_hz=live.nominal_rate_hz())

        def make_recorder(info: DemoInfo, on_error: Callable[[str], None]) -> Recorder:
            return library.create_writer(info, on_error=on_error)

        self._watchdog_timer = QtCore.QTimer(self)
        self._watchdog_timer.setInterval(40)   # with the loop's 80 ms timeout: a hold within ~120 ms
        self._watchdog_timer.timeout.connect(live.watchdog)
        self._watchdog_timer.start()
        teach = TeachMachine(make_info, make_recorder, mode_source=live.grasp_mode_now)
        live.teach = teach
        self.replays = ReplaySession(teach, library, self._status_interval_s, message=self.message,
                                     rehearsal_ghost=self.rehearsal_ghost, preflight_marker=self.preflight_marker,
                                     adapted_path_ready=self.adapted_path_ready)
        self.catalog = DemoCatalog(library, teach, self.views, message=self.message, demos_listed=self.demos_listed,
                                   path_ready=self.path_ready, figures_ready=self.figures_ready,
                                   episode_loaded=self.episode_loaded, preview_ready=self.preview_ready)
        teach.add_listener(self._on_teach_snapshot)
        self._teach = teach
        self.teach_changed.emit(teach.snapshot())
        self.catalog.refresh()

    @QtCore.Slot()
    def _shutdown_in_thread(self) -> None:
        if self._watchdog_timer is not None:
            self._watchdog_timer.stop()
        self.live_session.shutdown()
        teach = self._teach
        if teach is not None:
            teach.shutdown()
            teach.wait_playback(2.0)
            # a recording ended by the close must reach the disk whole (bounded: a dead disk
            # must not keep the window open for ever)
            teach.wait_recorder_closed(3.0)
        self._device = None

    def _on_teach_snapshot(self, snapshot: TeachSnapshot) -> None:
        # may come from the playback thread; a signal is safe from any thread
        from handteach.teach.machine import TeachState

        self.teach_changed.emit(snapshot)
        if self.replays is not None:
            self.replays.on_teach_snapshot(snapshot)
        state = snapshot.state
        ended_recording = self._last_teach_state is TeachState.RECORDING and state is not TeachState.RECORDING
        if self._last_teach_state is TeachState.PLAYING and state is not TeachState.PLAYING:
            self._plan_wanted.emit()   # the replay moved the objects: P would take another path now
        self._last_teach_state = state
        if ended_recording:
            teach = self._teach

            def refresh_when_written() -> None:
                # list the new file once its writer has finished it, not half-written
                if teach is not None:
                    teach.wait_recorder_closed(10.0)
                self.request_refresh.emit()   # queued back onto the worker thread

            threading.Thread(target=refresh_when_written, name="demo-writer-wait", daemon=True).start()

    @QtCore.Slot(str)
    def _press(self, key: str) -> None:
        teach = self._teach
        if teach is None:
            return
        if key.lower() in ("stop", "space", "esc"):
            # STOP, whatever the teach state: the arm stays still until the hand re-takes the pose
            self.live_session.disarm()
        elif key.lower() == "p" and self.replays is not None:
            # the hand lets go of the arm before a playback takes it
            self.live_session.hold()
            self.replays.play()   # adapted to the objects now, as recorded, or refused
            return
        result = teach.press(key)
        if not result.accepted:
            self.message.emit("info", result.reason)

    # -- the library -----------------------------------------------------------------------
    @QtCore.Slot(str)
    def _select(self, name: str) -> None:
        if self.catalog is not None:
            self.catalog.select(name)
            self._plan_wanted.emit()

    @QtCore.Slot(str, object, object, str)
    def _review(self, name: str, tag: object, trim_s: object, note: str) -> None:
        if self.catalog is not None:
            self.catalog.save_review(name, tag, trim_s, note)  # type: ignore[arg-type]

    @QtCore.Slot()
    def _delete_last(self) -> None:
        if self.catalog is not None:
            self.catalog.delete_last()

    @QtCore.Slot(int)
    def _preview(self, index: int) -> None:
        if self.catalog is not None:
            self.catalog.preview(index)

    @QtCore.Slot(str, str)
    def _rename(self, old: str, new: str) -> None:
        if self.catalog is not None:
            self.catalog.rename(old, new)

    @QtCore.Slot(str)
    def _delete(self, name: str) -> None:
        if self.catalog is not None:
            self.catalog.delete(name)

    @QtCore.Slot()
    def _refresh(self, select: str | None = None) -> None:
        if self.catalog is not None:
            self.catalog.refresh(select)

    # -- replays ---------------------------------------------------------------------------
    @QtCore.Slot(float)
    def _set_speed(self, scale: float) -> None:
        if self.replays is not None:
            self.replays.set_speed(scale)

    @QtCore.Slot(str)
    def _set_timing(self, timing: str) -> None:
        if self.replays is not None:
            self.replays.set_timing("fixed" if timing == "fixed" else "recorded")

    @QtCore.Slot(bool)
    def _set_adapt(self, adapt: bool) -> None:
        if self.replays is not None:
            self.replays.set_adapt(adapt, self._teach.selected if self._teach is not None else None)

    @QtCore.Slot()
    def _show_plan(self) -> None:
        from handteach.teach.machine import TeachState

        teach, replays = self._teach, self.replays
        if teach is not None and replays is not None and teach.state is TeachState.IDLE:
            replays.show_plan(teach.selected)

    # -- live control ----------------------------------------------------------------------
    @QtCore.Slot()
    def _drain_observation(self) -> None:
        has, value = self._mailbox.take()
        if not has:
            return
        # what submit_observation put: (observation or None, capture time [s])
        observation, capture_time_s = cast("tuple[HandObservation | None, float]", value)
        self.live_session.on_observation(observation, capture_time_s)

    @QtCore.Slot(float)
    def _set_source_rate(self, rate_hz: float) -> None:
        self.live_session.set_source_rate(rate_hz)

    @QtCore.Slot(str)
    def _set_source_name(self, name: str) -> None:
        self.live_session.set_source_name(name)

    @QtCore.Slot(bool)
    def _set_live_enabled(self, enabled: bool) -> None:
        self.live_session.set_enabled(enabled)

    @QtCore.Slot(str)
    def _set_mapping(self, name: str) -> None:
        self.live_session.set_mapping(name)

    @QtCore.Slot(object)
    def _set_calibration(self, calibration: CalibrationProfile | str | None) -> None:
        self.live_session.set_calibration(calibration)

    # -- the arm ---------------------------------------------------------------------------
    @QtCore.Slot(object)
    def _set_device(self, device: Device | None) -> None:
        replays = self.replays
        if replays is None:
            return
        if device is None:
            self.live_session.detach()
            replays.detach()
            self.adapted_path_ready.emit(None, "")
            self._device = None
            self.device_detached.emit()   # the device worker may disconnect it now
            return
        assert isinstance(device, Device)
        self._device = device
        self.robot = device.profile.name
        replays.attach(device)
        self._plan_wanted.emit()
        self.views.forget_model()
        if self.live_session.attach(device):
            self.live_ready.emit()
