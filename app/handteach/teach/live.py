"""The live control step: one hand observation in, at most one arm command out.

observation → One Euro filter → features → mapping → rate limit → ``device.move_to(q, 0.3 s,
non-blocking)`` and the gripper. Qt-free: the teleop command, ``handteach record`` and the GUI
all drive the arm through it, from whatever thread delivers the observations.

Safety rules it keeps:
- no command while the hand is lost, its landmarks are invalid (NaN, outside the image), or
  the activation pose is absent; the arm is told to hold at once (and by :meth:`watchdog`
  when observations stop coming at all), so it holds within 100 ms of the loss;
- each command moves every joint at most ``velocity_rad_s * dt`` from the previous one (dt:
  time between the frames), so neither a resumed hand nor a one-frame outlier makes a jump;
  after a hold, the first step starts from where the arm actually is;
- no command while the device has lost the arm (its driver died or froze) or its joint states
  arrive late (``max_state_late_s``): the arm holds; a lost arm also disarms, so control comes
  back only when the arm is back and the hand takes the pose again;
- after :meth:`disarm` (the operator's STOP, a playback that ended, a new source or mapping)
  the arm stays still even while the hand keeps its activation pose: control comes back only
  once the hand has been seen out of the pose (a fist) and takes it again.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from handteach.devices.base import CommandReport, Device
from handteach.hand.features import HandFeatures, HandPresence, compute_features
from handteach.hand.filters import LandmarkFilter
from handteach.hand.landmarks import HandObservation
from handteach.mapping.base import FloatArray, Mapping
from handteach.teach.latency import CommandEffectWatch, StateSeen, stage_latencies

LIVE = "live control"    # who the live loop is, to the arm's ArmControl


@dataclass(frozen=True)
class LiveControlConfig:
    moving_time_s: float = 0.3          # Seed B's live commands: smooth, yet follows the hand
    # The rate limit's dt is the time between frames, capped so that a long gap (a stalled
    # camera) does not allow one big step; the first step after a hold uses nominal_dt_s.
    nominal_dt_s: float = 1.0 / 30.0
    max_dt_s: float = 0.1
    # Fraction of the profile's joint velocity a live step may use (1.0: the device's limit).
    velocity_scale: float = 1.0
    # Observations stop arriving for this long → hold (the watchdog); below the 100 ms promise.
    loss_timeout_s: float = 0.08
    filter_landmarks: bool = True
    # A continuous gripper width is re-sent only when it changes by this much, so the
    # pinch's pixel jitter does not flood the gripper with commands.
    gripper_deadband_m: float = 0.002
    # Joint states arriving this much later than usual (a slow link) are no basis for a command:
    # at the PX100's 3 rad/s the arm may be 0.1 rad from what they say
    max_state_late_s: float = 0.04


@dataclass(frozen=True)
class CommandEvent:
    """A command that went to the device (what observers, e.g. the recorder, receive)."""

    q_rad: FloatArray                   # what the device accepted (after rate and joint limits)
    mapped_rad: FloatArray              # what the mapping asked for
    gripper_closed: bool
    capture_time_s: float               # of the frame it came from
    sent_time_s: float                  # time.monotonic() after the device took it
    frame_index: int
    report: CommandReport
    # per-stage durations [s] known when it left: landmarks, mapping, command (see teach.latency);
    # the last stage ("state") comes later, to the state observers, as a StateSeen of this seq
    stages_s: dict[str, float] = field(default_factory=dict)
    seq: int = -1                       # this command's number in its live loop

    @property
    def latency_s(self) -> float:
        return self.sent_time_s - self.capture_time_s


@dataclass(frozen=True)
class StepResult:
    # "sent", "inactive", "lost", "invalid", "refused", "disarmed", "not_owner", "arm_lost", "late_state"
    status: str
    features: HandFeatures | None = None
    command: CommandEvent | None = None
    presence_event: str | None = None   # "found" / "lost" when it changed on this frame


@dataclass
class LiveStats:
    frames: int = 0
    commands: int = 0
    holds: int = 0
    inactive: int = 0
    lost: int = 0
    invalid: int = 0
    refused: int = 0
    not_owner: int = 0                  # frames not sent because a replay owned the arm
    arm_lost: int = 0                   # frames not sent because the device had lost the arm
    late_state: int = 0                 # frames not sent because the joint states came late
    rate_limited: int = 0
    observer_errors: int = 0
    states_seen: int = 0                # commands the measured joints showed
    states_unseen: dict[str, int] = field(default_factory=dict)   # by reason (teach.latency.UNSEEN_REASONS)
    latencies_s: deque[float] = field(default_factory=lambda: deque(maxlen=100_000))

    def latency_ms(self) -> dict[str, float | None]:
        if not self.latencies_s:
            return {"p50": None, "p99": None}
        values = np.asarray(self.latencies_s) * 1000.0
        return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99))}


class LiveController:
    """Hand observations → arm commands, with the safety rules of the module docstring."""

    def __init__(self, device: Device, mapping: Mapping, config: LiveControlConfig | None = None,
                 landmark_filter: LandmarkFilter | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.device = device
        self.mapping = mapping
        self.config = config or LiveControlConfig()
        self.filter = landmark_filter or LandmarkFilter()
        self.clock = clock
        self.presence = HandPresence()
        self.stats = LiveStats()
        self._observers: list[Callable[[CommandEvent], None]] = []
        self._state_observers: list[Callable[[StateSeen], None]] = []
        self.effects = CommandEffectWatch()   # when the joints first show each command
        self._seq = 0
        self._lock = threading.RLock()     # step() and watchdog() may come from different threads
        self._last_q: FloatArray | None = None         # last sent target; None = holding
        self._last_capture_s: float | None = None
        self._last_seen_s: float | None = None         # clock time of the last observation
        self._gripper_closed: bool | None = None       # last gripper command; None = none yet
        self._gripper_width_m: float | None = None     # last continuous width sent
        self._armed = True                             # False: wait for the hand to re-take the pose
        self.mapping.reset(self.device.state().q_rad)

    # -- observers ----------------------------------------------------------------------
    def add_observer(self, callback: Callable[[CommandEvent], None]) -> None:
        """Called (on the stepping thread) with every command sent; keep it short."""
        self._observers.append(callback)

    def remove_observer(self, callback: Callable[[CommandEvent], None]) -> None:
        if callback in self._observers:
            self._observers.remove(callback)

    def add_state_observer(self, callback: Callable[[StateSeen], None]) -> None:
        """Called (on the stepping thread) when the joints first show a sent command, or when
        it is known they never will (superseded, held, no motion); keep it short."""
        self._state_observers.append(callback)

    def _publish_states(self, resolved: list[StateSeen]) -> None:
        for seen in resolved:
            if seen.state_s is not None:
                self.stats.states_seen += 1
            else:
                reason = seen.unseen or "unknown"
                self.stats.states_unseen[reason] = self.stats.states_unseen.get(reason, 0) + 1
            for callback in list(self._state_observers):
                try:
                    callback(seen)
                except Exception:  # a failing observer must not stop the arm's control
                    self.stats.observer_errors += 1

    def poll_state(self) -> None:
        """Read the measured joints now, so a waiting command's "state seen" is not left to the
        next frame (the watchdog's tick calls it)."""
        with self._lock:
            if self.effects.pending:
                q = self.device.state().q_rad
                self._publish_states(self.effects.observe(self.clock(), q))

    @property
    def commanding(self) -> bool:
        return self._last_q is not None

    # -- the step -----------------------------------------------------------------------
    def step(self, observation: HandObservation | None) -> StepResult:
        with self._lock:
            now = self.clock()
            self.stats.frames += 1
            valid = observation is not None and observation.is_valid()
            event = self.presence.update(observation if valid else None, now)
            if observation is None or not valid:
                status = "lost" if observation is None else "invalid"
                setattr(self.stats, status, getattr(self.stats, status) + 1)
                self._hold()             # disarmed stays disarmed: a tracker that misses one
                                         # frame of a hand still in the pose must not undo STOP
                self.filter.reset()      # a hand coming back must not be smeared with the old one
                return StepResult(status, presence_event=event)
            self._last_seen_s = now
            filtered = self.filter(observation) if self.config.filter_landmarks else observation
            features = compute_features(filtered)
            arm = self.device.state()
            if arm.error or not arm.connected:
                self.stats.arm_lost += 1
                self._hold()
                self._armed = False      # the arm coming back must not be snatched by a hand in the pose
                return StepResult("arm_lost", features, presence_event=event)
            if not self._armed:
                if not features.active:
                    self._armed = True   # the pose was let go: taking it again means "control"
                self.stats.inactive += 1
                return StepResult("inactive" if self._armed else "disarmed", features, presence_event=event)
            if arm.late_s > self.config.max_state_late_s:
                self.stats.late_state += 1
                self._hold()
                return StepResult("late_state", features, presence_event=event)
            q_ref = self._last_q if self._last_q is not None else arm.q_rad
            command = self.mapping.map(filtered, q_ref, features)
            if command is None:
                self.stats.inactive += 1
                self._hold()
                return StepResult("inactive", features, presence_event=event)
            mapped = self.clock()
            q = self._rate_limited(command.q_rad, q_ref, observation.capture_time_s)
            with self.device.arm_control.commanding(LIVE) as allowed:
                if not allowed:          # a replay owns the arm: the hand waits, nothing is sent
                    self.stats.not_owner += 1
                    self._last_q = None
                    return StepResult("not_owner", features, presence_event=event)
                report = self.device.move_to(q, self.config.moving_time_s, blocking=False)
                if report.sent and report.sent_rad is not None:
                    self._command_gripper(command.gripper_closed, command.gripper_width_m)
            if not report.sent or report.sent_rad is None:
                self.stats.refused += 1
                self._hold()
                return StepResult("refused", features, presence_event=event)
            sent = self.clock()
            # the feedback path: this read may show earlier commands; this one waits for later reads
            measured = np.asarray(self.device.state().q_rad, dtype=float)
            shown = self.effects.observe(self.clock(), measured)
            seq = self._seq
            self._seq += 1
            shown += self.effects.sent(seq, sent, measured, np.asarray(report.sent_rad, dtype=float))
            stages = stage_latencies(observation.capture_time_s, observation.extras.get("landmarks_time_s"),
                                     mapped, sent)
            self._last_q = np.asarray(report.sent_rad, dtype=float).copy()
            self._last_capture_s = observation.capture_time_s
            self.stats.commands += 1
            self.stats.latencies_s.append(sent - observation.capture_time_s)
            cmd_event = CommandEvent(self._last_q.copy(), np.asarray(command.q_rad, dtype=float),
                                     command.gripper_closed, observation.capture_time_s, sent,
                                     observation.frame_index, report, stages, seq)
            for callback in list(self._observers):
                try:
                    callback(cmd_event)
                except Exception:  # a failing observer must not stop the arm's control
                    self.stats.observer_errors += 1
            self._publish_states(shown)
            return StepResult("sent", features, cmd_event, event)

    def watchdog(self) -> bool:
        """Hold if observations stopped arriving; call it periodically. True if it held."""
        with self._lock:
            if self._last_q is None or self._last_seen_s is None:
                return False
            if self.clock() - self._last_seen_s <= self.config.loss_timeout_s:
                self.poll_state()
                return False
            self._hold()
            return True

    def hold(self) -> None:
        """Stop commanding and hold the arm where it is; the next active frame resumes."""
        with self._lock:
            self._hold()

    def disarm(self) -> None:
        """Hold now and stay still until the hand leaves the activation pose and takes it again
        (the operator's STOP must not be undone by the very next frame)."""
        with self._lock:
            self._hold()
            self._armed = False

    @property
    def armed(self) -> bool:
        return self._armed

    # -- internals ----------------------------------------------------------------------
    def _command_gripper(self, closed: bool, width_m: float | None) -> None:
        """Open/close on a change; a mapping with a continuous width (the Panda's) streams it."""
        if width_m is not None and np.isfinite(width_m):
            if self._gripper_width_m is None or abs(width_m - self._gripper_width_m) >= self.config.gripper_deadband_m:
                self._gripper_width_m = self.device.set_gripper(width_m, blocking=False)
            self._gripper_closed = closed
            return
        if closed != self._gripper_closed:
            if closed:
                self.device.close_gripper(blocking=False)
            else:
                self.device.open_gripper(blocking=False)
            self._gripper_closed = closed

    def _hold(self) -> None:
        if self._last_q is None:
            return
        self._publish_states(self.effects.drop_all("held"))
        with self.device.arm_control.commanding(LIVE) as allowed:
            if allowed:                  # a replay that took the arm is not stopped by the hand
                self.device.stop()
        self.stats.holds += 1
        self._last_q = None
        self._last_capture_s = None
        self.mapping.reset(self.device.state().q_rad)

    def _rate_limited(self, q_target: FloatArray, q_ref: FloatArray, capture_time_s: float) -> FloatArray:
        c = self.config
        if self._last_capture_s is None:
            dt = c.nominal_dt_s
        else:
            dt = float(np.clip(capture_time_s - self._last_capture_s, 1e-3, c.max_dt_s))
        max_step = self.device.profile.velocity_rad_s * c.velocity_scale * dt
        step = np.asarray(q_target, dtype=float) - q_ref
        clipped = np.clip(step, -max_step, max_step)
        if np.any(clipped != step):
            self.stats.rate_limited += 1
        return np.asarray(q_ref + clipped)
