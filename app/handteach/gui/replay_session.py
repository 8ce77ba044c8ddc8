"""P and L in the window, on the control thread: the arm's player (its speed and pace), P adapted
to where the objects are now (or refused, or as recorded), the adapted path shown before P, the
rehearsing twin's ghost, the marker on a step the preflight refused, and each replay's outcome
kept beside its recording."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore

from handteach.devices.base import Device
from handteach.gui.replay_plan import ReplayPlan, ReplayPlanner

if TYPE_CHECKING:
    from handteach.robot.kinematics import RobotModel
    from handteach.teach.demonstration import Demonstration
    from handteach.teach.machine import TeachMachine, TeachSnapshot, TeachState
    from handteach.teach.playback import PlaybackOptions, Player, Timing
    from handteach.teach.store import DemoLibrary

FloatArray = NDArray[np.float64]
REHEARSAL_GHOST_HZ = 30.0   # the rehearsal's ghost reaches the GUI thread at most this often


class ReplaySession:
    """The replays of the connected arm: one player per arm, its options kept across arms."""

    def __init__(self, teach: TeachMachine, library: DemoLibrary, min_interval_s: float, *,
                 message: QtCore.SignalInstance, rehearsal_ghost: QtCore.SignalInstance,
                 preflight_marker: QtCore.SignalInstance, adapted_path_ready: QtCore.SignalInstance) -> None:
        self.teach = teach
        self.library = library
        self._message = message
        self._rehearsal_ghost = rehearsal_ghost
        self._preflight_marker = preflight_marker
        self._adapted_path_ready = adapted_path_ready
        self.device: Device | None = None
        self.planner: ReplayPlanner | None = None
        self.speed_scale = 1.0
        self.timing: Timing = "recorded"
        self.adapt = True            # P adapts to where the objects are now, where the arm knows it
        self._adapted_player: Player | None = None   # the last adapted replay's player (its own scene)
        self._played_note = ""       # how the last replay played (adapted: what moved), for its log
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
        player = Player(device, self._options(PlaybackOptions()))
        player.rehearsal_observer = self._on_rehearsal_pose
        self.teach.player = player
        self.teach.probe = device_probe(device)
        self._adapted_player = None
        try:
            self.planner = ReplayPlanner(device)
        except Exception as exc:   # no scene, no model: P replays as recorded
            self.planner = None
            self._message.emit("error", f"adapted replays unavailable: {exc}")

    def detach(self) -> None:
        """Whatever plays stops; no player is left for the old arm."""
        teach = self.teach
        teach.shutdown()
        teach.wait_playback(2.0)
        teach.player = None
        teach.probe = None
        self.device = None
        self.planner = None
        self._adapted_player = None

    # -- options ---------------------------------------------------------------------------
    def _options(self, options: PlaybackOptions) -> PlaybackOptions:
        """options with the operator's speed and pace."""
        return replace(options, speed_scale=self.speed_scale, timing=self.timing)

    def _apply_options(self) -> bool:
        """The operator's speed and pace to every player of this arm (a replay under way included)."""
        try:
            for player in (self.teach.player, self._adapted_player):
                if player is not None:
                    player.options = self._options(player.options)
        except ValueError as exc:
            self._message.emit("error", str(exc))
            return False
        return self.teach.player is not None

    def set_speed(self, scale: float) -> None:
        self.speed_scale = float(scale)
        if self._apply_options():
            self._message.emit("info", f"replays at {self.speed_scale * 100:.0f} % speed")

    def set_timing(self, timing: Timing) -> None:
        """"recorded": each step when it was recorded; "fixed": every step the player's step time (Seed B's)."""
        self.timing = timing
        if self._apply_options():
            pace = ("at the pace they were recorded" if timing == "recorded"
                    else f"at {self._options_now().step_time_s:.1f} s a step")
            self._message.emit("info", f"replays {pace}")

    def _options_now(self) -> PlaybackOptions:
        from handteach.teach.playback import PlaybackOptions

        player = self.teach.player
        return player.options if player is not None else self._options(PlaybackOptions())

    def set_adapt(self, adapt: bool, demo: Demonstration | None) -> None:
        self.adapt = adapt
        self.show_plan(demo)

    # -- P ---------------------------------------------------------------------------------
    def _plan(self, demo: Demonstration) -> ReplayPlan:
        if self.planner is None:
            return ReplayPlan(demo, "as recorded" if not self.adapt else "as recorded (no scene to adapt to)")
        return self.planner.plan(demo, self.adapt)

    def play(self) -> None:
        """P from idle: the selection adapted to where the objects are now (or as recorded, saying
        why), or refused with the reason; nothing moves before the replay's own preflight passed."""
        from handteach.teach.machine import TeachState
        from handteach.teach.playback import PlaybackOptions, Player

        teach = self.teach
        demo = teach.selected
        device = self.device
        if teach.state is not TeachState.IDLE or demo is None or not demo.steps or device is None \
                or teach.player is None or teach.player.playing:
            # a stop, a refusal said by the machine (recording, nothing selected, no arm)
            answer = teach.press("P")
            if not answer.accepted:
                self._message.emit("info", answer.reason)
            return
        if self.adapt and self.planner is not None and self.planner.poses_known:
            # the inverse kinematics of every step may take a second or two: say what P is doing
            self._message.emit("info", "P: adapting the replay to where the objects are now…")
        plan = self._plan(demo)
        self._show(plan)
        if plan.refused is not None:
            reason = plan.refused if "nothing moved" in plan.refused else f"{plan.refused}; nothing moved"
            self._message.emit("error", f"P refused, not adapted to where the objects are now: {reason}")
            self._log(teach.snapshot().selected, {"ok": False, "failed": f"not adapted: {plan.refused}"})
            return
        player: Player | None = None
        if plan.adapted is not None:
            # its own player: the scene as it stands now for its preflight, the objects left where they
            # are (a simulator puts them back where they were placed), and a real arm rehearses every
            # adapted path afresh
            player = Player(device, self._options(PlaybackOptions(restore_objects=plan.restore_objects)),
                            scene=plan.scene_now)
            player.rehearsal_observer = self._on_rehearsal_pose
            self._adapted_player = player
        self._played_note = plan.note
        result = teach.play(plan.demo, player, note=plan.note)
        if not result.accepted:
            self._message.emit("info", result.reason)

    def show_plan(self, demo: Demonstration | None) -> None:
        """The path P would take now, beside the recorded one (the selection, a toggled adaptation)."""
        if demo is None or not demo.steps or self.device is None:
            self._adapted_path_ready.emit(None, "")
            return
        self._show(self._plan(demo))

    def _show(self, plan: ReplayPlan) -> None:
        if plan.adapted is not None:
            self._adapted_path_ready.emit(np.asarray(plan.adapted.ee_path_m, dtype=float), f"P: {plan.note}")
        elif plan.refused is not None:
            self._adapted_path_ready.emit(None, f"P refused: {plan.refused}")
        else:
            self._adapted_path_ready.emit(None, f"P: {plan.note}")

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
        if result is None:
            return
        drift = result.drift
        report = result.preflight
        self._log(name, {"ok": bool(result.ok), "failed": result.failed, "stopped": bool(result.stopped),
                         "drift": drift.to_json() if drift is not None else None,
                         "preflight": report.to_json() if report is not None else None,
                         "played": self._played_note})

    def _log(self, name: str | None, outcome: dict[str, object]) -> None:
        if name is None:
            return
        device = self.device
        record = {"kind": "replay", "robot": getattr(getattr(device, "profile", None), "name", None),
                  "device": getattr(device, "name", None), **outcome}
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
        demo = self.teach.played or self.teach.selected     # an adapted replay: the adapted steps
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
