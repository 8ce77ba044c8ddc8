"""P and L in the window, on the control thread: the arm's player (its speed), the rehearsing
twin's ghost, the marker on a step the preflight refused, and each replay's outcome kept beside
its recording."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore

from handteach.devices.base import Device

if TYPE_CHECKING:
    from handteach.robot.kinematics import RobotModel
    from handteach.teach.machine import TeachMachine, TeachSnapshot, TeachState
    from handteach.teach.store import DemoLibrary

FloatArray = NDArray[np.float64]
REHEARSAL_GHOST_HZ = 30.0   # the rehearsal's ghost reaches the GUI thread at most this often


class ReplaySession:
    """The replays of the connected arm: one player per arm, its options kept across arms."""

    def __init__(self, teach: TeachMachine, library: DemoLibrary, min_interval_s: float, *,
                 message: QtCore.SignalInstance, rehearsal_ghost: QtCore.SignalInstance,
                 preflight_marker: QtCore.SignalInstance) -> None:
        self.teach = teach
        self.library = library
        self._message = message
        self._rehearsal_ghost = rehearsal_ghost
        self._preflight_marker = preflight_marker
        self.device: Device | None = None
        self.speed_scale = 1.0
        # the rehearsal's ghost: its own model (it runs on the playback thread), wall-clock throttled
        self._rehearsal_model: RobotModel | None = None
        self._rehearsal_ghost_s = 0.0
        self._rehearsal_interval_s = max(min_interval_s, 1.0 / REHEARSAL_GHOST_HZ)
        self._last_state: TeachState | None = None

    # -- the arm ---------------------------------------------------------------------------
    def attach(self, device: Device) -> None:
        """A new arm gets its player (with the operator's replay speed) and the step probe."""
        from handteach.teach.playback import PlaybackOptions, Player
        from handteach.teach.step_probe import device_probe

        self.device = device
        player = Player(device, PlaybackOptions(speed_scale=self.speed_scale))
        player.rehearsal_observer = self._on_rehearsal_pose
        self.teach.player = player
        self.teach.probe = device_probe(device)

    def detach(self) -> None:
        """Whatever plays stops; no player is left for the old arm."""
        teach = self.teach
        teach.shutdown()
        teach.wait_playback(2.0)
        teach.player = None
        teach.probe = None
        self.device = None

    # -- options ---------------------------------------------------------------------------
    def set_speed(self, scale: float) -> None:
        self.speed_scale = float(scale)
        player = self.teach.player
        if player is None:
            return
        try:
            player.options = replace(player.options, speed_scale=self.speed_scale)
        except ValueError as exc:
            self._message.emit("error", str(exc))
            return
        self._message.emit("info", f"replays at {self.speed_scale * 100:.0f} % speed")

    # -- what a replay shows -----------------------------------------------------------------
    def on_teach_snapshot(self, snapshot: TeachSnapshot) -> None:
        """A replay's start clears the old marker; its end marks a refused step and logs the outcome
        (may come from the playback thread)."""
        from handteach.teach.machine import TeachState

        state = snapshot.state
        if state is TeachState.PLAYING and self._last_state is not TeachState.PLAYING:
            self._preflight_marker.emit(None)
        elif self._last_state is TeachState.PLAYING and state is not TeachState.PLAYING:
            self._mark_refused_step()
            self._log_replay(snapshot.selected)
        self._last_state = state

    def _on_rehearsal_pose(self, q_rad: FloatArray | None) -> None:
        """A pose of the rehearsing twin (the playback thread): the ghost, at a capped rate."""
        if q_rad is None:
            self._rehearsal_ghost_s = 0.0
            self._rehearsal_ghost.emit(None)
            return
        now = time.monotonic()
        if now - self._rehearsal_ghost_s < self._rehearsal_interval_s:
            return
        device = self.device
        if device is None:
            return
        try:
            from handteach.robot.kinematics import RobotModel

            model = self._rehearsal_model
            if model is None or model.profile.name != device.profile.name:
                model = self._rehearsal_model = RobotModel(device.profile)
            poses = {name: model.frame_pose(q_rad, name) for name in model.frame_names()}
        except Exception:
            return   # no kinematic model of this arm: the rehearsal runs unseen
        self._rehearsal_ghost_s = time.monotonic()   # the emission's time: the cap holds between signals
        self._rehearsal_ghost.emit(poses)

    def _log_replay(self, name: str | None) -> None:
        """Keep the outcome (a refusal, a drift stop and its reason) beside the recording."""
        result = self.teach.last_result
        if name is None or result is None:
            return
        drift = result.drift
        report = result.preflight
        device = self.device
        record = {"kind": "replay", "robot": getattr(getattr(device, "profile", None), "name", None),
                  "device": getattr(device, "name", None), "ok": bool(result.ok), "failed": result.failed,
                  "stopped": bool(result.stopped), "drift": drift.to_json() if drift is not None else None,
                  "preflight": report.to_json() if report is not None else None}
        try:
            self.library.record_replay(name, record)
        except Exception:
            pass   # a read-only library: the outcome is still shown

    def _mark_refused_step(self) -> None:
        """A refused preflight: the offending step's gripper position, for a marker on the path."""
        from handteach.robot.kinematics import RobotModel

        result = self.teach.last_result
        report = result.preflight if result is not None else None
        first = report.first if report is not None else None
        demo = self.teach.selected
        if first is None or demo is None or not 0 <= first.step < len(demo.steps):
            return
        try:
            # its own model: this may run on the playback thread while the worker uses another
            device = self.device
            if device is None:
                return
            position = RobotModel(device.profile).frame_position(demo.steps[first.step].q_rad)
        except Exception:
            return
        self._preflight_marker.emit((np.asarray(position, dtype=float), first.message()))
