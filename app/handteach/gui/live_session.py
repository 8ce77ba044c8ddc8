"""The live loop on the control thread: each hand observation mapped onto the arm (the Seed-B joint
mapping or the Cartesian QP, with the grasp modes in a scene), and what the mode indicator and
the ghost arm show of it (ControlStatus)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore

from handteach.devices.base import Device
from handteach.gui.worker_thread import MAX_SIGNAL_HZ
from handteach.hand.gesture_hold import GestureEvent, GestureTracker
from handteach.hand.gestures import GestureClassifier, GestureResult
from handteach.hand.landmarks import HandObservation

if TYPE_CHECKING:
    from handteach.mapping.base import Mapping
    from handteach.mapping.calibration import CalibrationProfile
    from handteach.mapping.seed_b import SeedBConfig
    from handteach.mapping.workspace import WorkspaceTransform
    from handteach.robot.kinematics import RobotModel
    from handteach.teach.latency import StateSeen
    from handteach.teach.live import CommandEvent, LiveController
    from handteach.teach.machine import TeachMachine
    from handteach.teach.modes import ModeMachine

FloatArray = NDArray[np.float64]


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
    gesture: str | None = None         # the hand's gesture in the last frame (GestureResult.best)
    gesture_confidence: float = 0.0
    gesture_held: bool = False         # that gesture has been held long enough and fired


class LiveSession:
    """Hand → arm on the control thread: the live controller of the connected arm, its mapping and
    calibration, the grasp modes, and the throttled status (with the commanded target's ghost).

    Everything here runs on the control worker's thread, but the teach machine's recording
    observers, which the live controller calls as it sends."""

    def __init__(self, mapping: str, status_hz: float, *, message: QtCore.SignalInstance,
                 status_changed: QtCore.SignalInstance, latency_sample: QtCore.SignalInstance,
                 mapping_changed: QtCore.SignalInstance, calibration_changed: QtCore.SignalInstance,
                 gesture_fired: QtCore.SignalInstance | None = None) -> None:
        self.mapping_name = mapping
        self._message = message
        self._status_changed = status_changed
        self._latency_sample = latency_sample
        self._mapping_changed = mapping_changed
        self._calibration_changed = calibration_changed
        self._status_interval_s = 1.0 / min(status_hz, MAX_SIGNAL_HZ)
        self._last_status_s = 0.0
        self._last_status: ControlStatus | None = None
        self.teach: TeachMachine | None = None   # set once the control thread has made it
        self.device: Device | None = None
        self.live: LiveController | None = None
        self.modes: ModeMachine | None = None    # the grasp mode machine (Cartesian mapping in a scene)
        self.source_name = ""
        self._source_rate_hz: float | None = None   # the running source's nominal frame rate
        self.seed_b_config: SeedBConfig | None = None       # from the current calibration; None: defaults
        self.workspace: WorkspaceTransform | None = None    # from the current calibration; None: defaults
        self.calibration_name = ""
        self._hand_found = False
        self._control_active = False
        self._paused = False
        self._suspended = False
        self._was_playing = False
        self._commanded_q: FloatArray | None = None
        self._latency_ms: float | None = None
        self._ghost_model: RobotModel | None = None
        self._last_ghost: dict[str, FloatArray] | None = None
        self._last_ghost_s = 0.0
        # gestures, on this thread: each observation classified, held gestures fired as events
        self._gesture_fired = gesture_fired
        self.gestures = GestureClassifier()
        self.gesture_holds = GestureTracker()
        self.gesture: GestureResult | None = None
        self._gesture_held: set[str] = set()     # names fired in their current run

    # -- the arm ---------------------------------------------------------------------------
    def attach(self, device: Device) -> bool:
        """A new arm: its live loop (disarmed); False where no mapping fits it (said in a message)."""
        self.device = device
        self.live = self._make_live_control(device)
        self.disarm()
        return self.live is not None

    def detach(self) -> None:
        """No more live commands: the arm holds (if it still can)."""
        live = self.live
        self.live = None
        self.modes = None
        if live is not None:
            try:
                live.hold()
            except Exception:
                pass  # the device may already be gone; nothing more is sent to it
        self.device = None
        self._control_active = False
        self.publish_status(None)

    def hold(self) -> None:
        """The hand lets go of the arm (before a playback takes it)."""
        if self.live is not None:
            try:
                self.live.hold()
            except Exception:
                pass

    def shutdown(self) -> None:
        self.live = None

    # -- observations ----------------------------------------------------------------------
    def on_observation(self, observation: HandObservation | None, capture_time_s: float | None = None) -> None:
        """One hand (or none) from the tracking thread's mailbox: to the teach machine, to the arm.
        ``capture_time_s``: the frame's capture time (a frame without a hand has no observation
        to carry it)."""
        self._hand_found = observation is not None and observation.is_valid()
        self._classify_gesture(observation, capture_time_s)
        teach = self.teach
        if self._hand_found and teach is not None and observation is not None:
            teach.on_observation(observation)
        self.publish_status(self._live_step(observation))

    def _classify_gesture(self, observation: HandObservation | None, capture_time_s: float | None) -> None:
        """The frame's gesture, and the held gestures it completes (emitted as GestureEvents)."""
        try:
            result = self.gestures.classify(observation)
        except Exception as exc:   # a gesture must never stop the arm's control
            self._message.emit("error", f"gestures: {exc}")
            result = None
        self.gesture = result
        if observation is not None:
            t = observation.capture_time_s
        else:
            t = capture_time_s if capture_time_s is not None else time.monotonic()
        events: list[GestureEvent] = self.gesture_holds.update(t, result)
        holding = self.gesture_holds.holding()
        self._gesture_held = {name for name in self._gesture_held if name in holding}
        for event in events:
            self._gesture_held.add(event.name)
            if self._gesture_fired is not None:
                self._gesture_fired.emit(event)

    def _live_step(self, observation: HandObservation | None) -> dict[str, FloatArray] | None:
        """Map the hand onto the arm and send the command; the ghost of what was commanded."""
        from handteach.teach.machine import TeachState

        live = self.live
        teach = self.teach
        playing = teach is not None and teach.state is TeachState.PLAYING
        if playing:
            self._was_playing = True
        elif self._was_playing:
            # a playback stopped or ended: the hand, still in the pose, must not snatch the arm
            self._was_playing = False
            self.disarm()
        if live is None or playing or self._suspended:
            self._control_active = False
            self._paused = live is not None and self._suspended
            return None
        self._commanded_q = None
        try:
            result = live.step(observation)
        except Exception as exc:  # a device fault mid-step: report, keep the thread alive
            self._message.emit("error", f"live control: {exc}")
            self._control_active = False
            return None
        self._control_active = result.status == "sent"
        self._paused = result.status == "disarmed"
        if self._commanded_q is None:
            return None
        return self._ghost_poses(self._commanded_q)

    def _on_live_command(self, event: CommandEvent) -> None:
        """Live-loop observer (this thread): the teach machine records what was sent."""
        q = np.asarray(event.q_rad, dtype=float)
        self._commanded_q = q
        modes = self.modes
        if modes is not None:
            try:
                modes.update(q, bool(event.gripper_closed), float(event.capture_time_s),
                             getattr(getattr(self.live, "mapping", None), "last_recommendation", None))
            except Exception as exc:  # the grasp modes must not stop the arm's control
                self._message.emit("error", f"grasp modes: {exc}")
        self._latency_ms = 1000.0 * float(event.latency_s)
        stages = dict(getattr(event, "stages_s", {}) or {})
        if self.teach is not None:
            # the live loop's event itself: the step keeps its per-stage latency
            self.teach.on_command(event)
        if stages:
            self._latency_sample.emit(time.monotonic(), stages)

    def _on_state_seen(self, seen: StateSeen) -> None:
        """Live-loop state observer (this thread): a command's last stage, for the step and the chart."""
        if self.teach is not None:
            self.teach.on_state_seen(seen)
        state_s = getattr(seen, "state_s", None)
        if state_s is not None:
            self._latency_sample.emit(time.monotonic(), {"state": float(state_s)})

    def watchdog(self) -> None:
        """Hold the arm when observations stop coming (a frozen camera, a stopped source)."""
        live = self.live
        if live is not None:
            try:
                if live.watchdog():
                    self._control_active = False
                    self.publish_status(None)
            except Exception as exc:
                self._message.emit("error", f"live control: {exc}")

    def grasp_mode_now(self) -> tuple[str | None, float | None]:
        """For each recorded step: the grasp mode and margin (this thread, after the update)."""
        modes = self.modes
        if modes is None:
            return None, None
        snap = modes.snapshot()
        return snap.mode.value, snap.grasp_margin

    # -- arming ----------------------------------------------------------------------------
    def disarm(self) -> None:
        """Hold the arm and keep it still until the hand leaves the activation pose and takes it again."""
        live = self.live
        if live is not None:
            try:
                live.disarm()
            except Exception as exc:
                self._message.emit("error", f"live control: {exc}")
        self._control_active = False
        self._paused = live is not None and not bool(getattr(live, "armed", True))
        self.publish_status(None)

    def set_enabled(self, enabled: bool) -> None:
        self._suspended = not enabled
        self.disarm()

    # -- the source ------------------------------------------------------------------------
    def set_source_name(self, name: str) -> None:
        if name != self.source_name:
            self._source_rate_hz = None    # a new source: its rate comes once it has opened
        self.source_name = name
        self.disarm()   # a new hand (or camera) must take the activation pose before it drives the arm

    def set_source_rate(self, rate_hz: float) -> None:
        self._source_rate_hz = float(rate_hz) if rate_hz > 0 else None

    def nominal_rate_hz(self) -> float:
        """What a recording promises: the source's frame rate, or the live loop's own rate without one."""
        if self._source_rate_hz is not None:
            return self._source_rate_hz
        from handteach.teach.live import LiveControlConfig

        config = getattr(self.live, "config", None) or LiveControlConfig()
        return 1.0 / float(config.nominal_dt_s)

    # -- mapping and calibration ------------------------------------------------------------
    def set_mapping(self, name: str) -> None:
        if name == self.mapping_name:
            return
        self.mapping_name = name
        self._rebuild()

    def set_calibration(self, calibration: CalibrationProfile | str | None) -> None:
        """A calibration profile (or its name, read here: disk work) for both mappings."""
        from handteach.mapping.calibration import CalibrationProfile, load_profile_named

        name = ""
        if isinstance(calibration, str) and calibration:
            try:
                calibration = load_profile_named(calibration)
            except Exception as exc:
                self._calibration_changed.emit("", f"calibration '{calibration}' not loaded: {exc}")
                return
        if isinstance(calibration, CalibrationProfile):
            self.seed_b_config, self.workspace, name = calibration.seed_b, calibration.workspace, calibration.name
        else:
            self.seed_b_config, self.workspace = None, None
        self.calibration_name = name
        self._calibration_changed.emit(name, "")
        self._rebuild()

    def calibration_json(self) -> dict[str, object]:
        """The calibration a recording states it was made with."""
        calibration: dict[str, object] = {"name": self.calibration_name}
        if self.seed_b_config is not None:
            from handteach.mapping.calibration import seed_b_to_json

            calibration["seed_b"] = seed_b_to_json(self.seed_b_config)
        if self.workspace is not None:
            calibration["workspace"] = self.workspace.to_dict()
        return calibration

    def _rebuild(self) -> None:
        self.hold()
        self.live = self._make_live_control(self.device) if self.device is not None else None
        self.disarm()   # the new loop must not head for a hand that was already in the pose

    def _make_live_control(self, device: Device) -> LiveController | None:
        """The live loop for this arm, or None where no mapping fits it (said in a message)."""
        from handteach.teach.live import LiveController

        mapping = self._make_mapping(device)
        if mapping is None:
            return None
        try:
            live = LiveController(device, mapping)
        except Exception as exc:
            self._message.emit("error", f"live control unavailable: {exc}")
            return None
        self.modes = self._make_modes(device, mapping)
        live.add_observer(self._on_live_command)
        live.add_state_observer(self._on_state_seen)
        return live

    def _make_modes(self, device: Device, mapping: Mapping) -> ModeMachine | None:
        """The grasp mode machine where the Cartesian mapping works in a scene with objects."""
        scene = getattr(mapping, "scene", None)
        if scene is None or not scene.graspables or getattr(mapping, "retargeter", None) is None:
            return None
        # only the Cartesian mapping has a retargeter: its module is loaded already
        from handteach.mapping.cartesian import CartesianMapping
        from handteach.teach.modes import ModeMachine

        if not isinstance(mapping, CartesianMapping):
            return None
        # a simulator tells whether the fingers hold the object; a real arm cannot
        sensor = device if hasattr(device, "finger_contacts") and hasattr(device, "object_pose") else None
        return ModeMachine(mapping.robot, scene, mapping.retargeter, sensor)  # type: ignore[arg-type]

    def _make_mapping(self, device: Device) -> Mapping | None:
        from handteach.mapping.seed_b import SeedBMapping

        profile = device.profile
        if self.mapping_name == "joint":
            if profile.dof == 4:
                return SeedBMapping(self.seed_b_config, profile)
            # the Seed-B gestures drive a 4-joint arm only: any other arm gets the Cartesian mapping
            self.mapping_name = "cartesian"
            self._mapping_changed.emit("cartesian")
            self._message.emit("info", f"the joint (Seed-B) mapping drives a 4-joint arm like the PX100; "
                                       f"switched to the Cartesian mapping for the {profile.display_name}")
        if self.mapping_name == "cartesian":
            try:
                from handteach.mapping.cartesian import CartesianMapping

                return CartesianMapping(profile, scene=getattr(device, "scene", None), transform=self.workspace)
            except Exception as exc:
                self._message.emit("error", f"the Cartesian mapping cannot start: {exc}")
                return None
        self._message.emit("info", f"unknown mapping '{self.mapping_name}'")
        return None

    # -- status ----------------------------------------------------------------------------
    def _status(self, ghost: dict[str, FloatArray] | None) -> ControlStatus:
        q = self._commanded_q if ghost is not None else None
        grasp = None
        mapping = getattr(self.live, "mapping", None)
        recommendation = getattr(mapping, "last_recommendation", None)
        if recommendation is not None and self._control_active:
            grasp = np.asarray(recommendation.candidate.center_m, dtype=float)
        mode = self.modes.snapshot() if self.modes is not None else None
        gesture = self.gesture
        best = gesture.best if gesture is not None else None
        return ControlStatus(self._hand_found, self._control_active, self.mapping_name, ghost, q, grasp,
                             self._latency_ms, self._paused, self._suspended,
                             None if mode is None else mode.mode.value, None if mode is None else mode.grasp_margin,
                             None if mode is None else mode.target_object, "" if mode is None else mode.reason,
                             mode is not None and mode.feasible, best,
                             gesture.confidence if gesture is not None else 0.0,
                             best is not None and best in self._gesture_held)

    def _ghost_poses(self, q_rad: FloatArray) -> dict[str, FloatArray] | None:
        from handteach.robot.kinematics import RobotModel

        device = self.device
        if device is None:
            return None
        now = time.monotonic()
        if now - self._last_ghost_s < self._status_interval_s:
            return self._last_ghost
        try:
            if self._ghost_model is None or self._ghost_model.profile.name != device.profile.name:
                self._ghost_model = RobotModel(device.profile)
            model = self._ghost_model
            self._last_ghost = {name: model.frame_pose(q_rad, name) for name in model.frame_names()}
        except Exception:
            self._last_ghost = None
        self._last_ghost_s = now
        return self._last_ghost

    def publish_status(self, ghost: dict[str, FloatArray] | None) -> None:
        """The status now, at most at the status rate unless something the indicator shows changed."""
        now = time.monotonic()
        status = self._status(ghost)
        last = self._last_status
        changed = last is None or (
            status.hand_found, status.control_active, status.paused, status.suspended, status.mapping,
            status.grasp_mode, status.gesture, status.gesture_held) != (
            last.hand_found, last.control_active, last.paused, last.suspended, last.mapping, last.grasp_mode,
            last.gesture, last.gesture_held)
        if changed or now - self._last_status_s >= self._status_interval_s:
            self._last_status_s = now
            self._last_status = status
            self._status_changed.emit(status)
