"""Replaying a demonstration on any Device, as Seed B did.

1. Approach: one blocking move to the first recorded pose with a long moving time (3 s by
   default, 2–10 s) and the first gripper state. When the arm is far away the move is
   stretched so no joint exceeds ``approach_speed_rad_s``; the steps start only once the
   arm is within ``start_tolerance_rad`` of the first pose.
2. Steps: by default each recorded command is sent when it was recorded, with the live loop's
   moving time ("recorded" timing: a 30 Hz recording replays at the pace it was shown); or
   every step with the same moving time ("fixed": Seed B's 0.5–0.7 s, for sparse recordings).
   A change of the gripper state is carried out once the arm has reached that step's pose.
3. Loop: back to the first pose and again, while looping is on.

Speed: ``speed_scale`` (0.1–1.0) stretches every step's moving time (and the recorded
intervals) by 1/scale.

Drift watchdog: the player keeps its own copy of the motion it commanded (the same
minimum-jerk profile the device plans) and, while it waits, compares the measured joints and
end-effector position with it. When they drift apart by more than ``drift_joint_rad`` or
``drift_ee_m`` the arm is stopped and holds, and the result says why (blocked: it stands
while the plan moves on — a collision or an obstacle holding it; or it moves but off the
plan — a slipping or saturated controller).

``stop()`` may be called from any thread: the player stops at once and the arm holds where
it is. Time passes through a :class:`PlaybackClock`, so the same player runs on a worker
thread against a wall-clock arm and inline against the simulator's fast clock.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np

from handteach.devices.base import Device, DeviceError, DeviceState, FloatArray
from handteach.robot.scene import Scene
from handteach.robot.trajectory import MotionPlan, plan_within_limits
from handteach.teach.demonstration import Demonstration, DemoStep, ObjectPose
from handteach.teach.drift import DriftCause, judge_drift
from handteach.teach.preflight import (
    APPROACH_BLOCKED,
    ClearanceModel,
    PreflightOptions,
    PreflightReport,
    preflight,
)

if TYPE_CHECKING:
    from handteach.robot.kinematics import RobotModel

Timing = Literal["fixed", "recorded"]
PLAYBACK = "a replay"    # who the player is, to the arm's ArmControl
DRIFT_WINDOW_S = 0.3     # how far back the drift watchdog looks to tell a blocked arm from a slipping one
GRIPPER_OPEN_SLACK_M = 0.002   # fingers this near their open width are open
# an arm at P touching something, or with a part this near its gripper, first lifts its gripper this
# far straight up (within this error) and this fast
NEAR_PART_M = 0.04
LIFT_OFF_M = 0.06
LIFT_OFF_ERROR_M = 0.005
LIFT_OFF_TIME_S = 1.5
PARTS_AWAY_M = (20.0, 20.0, 0.1)   # where the parts wait, far off (a metre apart), while the arm approaches
HELD_PART_M = 0.03       # a part recorded this close to the gripper, the gripper closed, is held by it


@dataclass(frozen=True)
class PlaybackOptions:
    approach_time_s: float = 3.0         # Seed B: a long first move (2–10 s), so nobody is surprised
    step_time_s: float = 0.6             # timing "fixed": Seed B's 0.5–0.7 s per (sparse) recorded step
    # "recorded" (the default): each step is sent when it was recorded, as the live loop sent it, so
    # a 30 Hz recording replays at the pace it was shown; "fixed": every step takes step_time_s
    timing: Timing = "recorded"
    # "recorded" timing: a step's moving time is at least the live loop's (0.3 s), so the arm follows
    # the recorded commands as smoothly as it followed them live; sparser steps take their interval
    recorded_moving_time_s: float = 0.3
    approach_speed_rad_s: float = 0.5    # a far arm approaches no faster than this (any joint)
    start_tolerance_rad: float = 0.02    # the steps start only this close to the first pose
    settle_timeout_s: float = 3.0        # how long to wait for the arm to come within tolerance
    gripper_settle_s: float | None = None  # wait after a gripper change; None: full travel time
    min_step_time_s: float = 0.02        # "recorded" timing: floor for steps recorded in a burst
    # Steps closer than this (max over joints) to the last kept one, with the same gripper
    # state, are merged. A live recording holds a step per camera frame (30 Hz); replayed at
    # Seed B's 0.6 s a step it would run 18x slower than shown. None: every step is played.
    waypoint_spacing_rad: float | None = None
    speed_scale: float = 1.0             # replay at this fraction of the recorded/step pace (0.1–1.0)
    # drift watchdog: stop and hold when measured and planned motion are this far apart
    drift_joint_rad: float | None = 0.15   # any joint; None: no joint check
    drift_ee_m: float | None = 0.03        # end-effector position; None: no Cartesian check
    watch_interval_s: float = 0.02         # how often the watchdog compares them
    # the measured state may lag the plan by the device's own latency (a ROS trajectory stream,
    # a servo loop): it is compared with the plan anywhere in the last drift_lag_s
    drift_lag_s: float = 0.2
    preflight: bool = True                 # check the demonstration against this arm and scene first
    # a real arm's first replay of a demonstration runs in the simulator first (False: skip it)
    rehearse_on_real_arm: bool = True
    clearance_m: float = 0.02              # preflight: clearance δ from the scene's obstacles
    # a simulator puts the movable objects back where the demonstration found them before each cycle
    # (a real arm's operator places the parts); False: they stay where they are
    restore_objects: bool = True

    def __post_init__(self) -> None:
        if not 0.1 - 1e-9 <= self.speed_scale <= 1.0 + 1e-9:
            raise ValueError(f"speed scale must be 10–100 %, not {self.speed_scale * 100:.0f} %")
        for label, value in (("joint drift threshold", self.drift_joint_rad), ("end-effector drift threshold",
                                                                                self.drift_ee_m)):
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be positive, not {value}")
        if not 2.0 <= self.approach_time_s <= 10.0:
            raise ValueError(f"approach time must be 2–10 s, not {self.approach_time_s}")
        if not 0.05 <= self.step_time_s <= 10.0:
            raise ValueError(f"step time must be 0.05–10 s, not {self.step_time_s}")
        if self.timing not in ("fixed", "recorded"):
            raise ValueError(f"timing is 'fixed' or 'recorded', not {self.timing!r}")
        if self.approach_speed_rad_s <= 0 or self.start_tolerance_rad <= 0:
            raise ValueError("approach speed and start tolerance must be positive")
        if self.waypoint_spacing_rad is not None and self.waypoint_spacing_rad <= 0:
            raise ValueError("waypoint spacing must be positive (or None for every step)")


def waypoint_indices(demo: Demonstration, spacing_rad: float | None) -> list[int]:
    """Indices of the steps playback visits: all of them, or a thinned path that keeps the
    first and last step, every gripper change, and a step wherever the arm has moved by
    spacing_rad (any joint) since the last kept one."""
    steps = demo.steps
    if spacing_rad is None or len(steps) <= 2:
        return list(range(len(steps)))
    kept = [0]
    for i in range(1, len(steps)):
        last = steps[kept[-1]]
        step = steps[i]
        # a grasp mode change is kept as well, so the replay passes through every recorded mode
        if (step.gripper_closed != last.gripper_closed or step.mode != steps[i - 1].mode or i == len(steps) - 1
                or float(np.max(np.abs(step.q_rad - last.q_rad))) >= spacing_rad):
            kept.append(i)
    return kept


# -- clocks -------------------------------------------------------------------------------
class PlaybackClock(Protocol):
    def now_s(self) -> float: ...

    def sleep(self, seconds: float, stop: threading.Event) -> bool:
        """Let time pass; False if stop was set meanwhile."""


class WallClock:
    """Real arms and the realtime simulator: time passes by itself."""

    def now_s(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float, stop: threading.Event) -> bool:
        return not stop.wait(max(seconds, 0.0))


class FastSimClock:
    """The simulator's fast clock: sleeping steps the physics, in slices so stop() is prompt."""

    def __init__(self, device: Device, slice_s: float = 0.05,
                 on_slice: Callable[[], None] | None = None) -> None:
        self.device = device
        self.slice_s = slice_s
        self.on_slice = on_slice     # after every slice of physics (the rehearsal's ghost)

    def now_s(self) -> float:
        return float(self.device.state().time_s)

    def sleep(self, seconds: float, stop: threading.Event) -> bool:
        advance: Callable[[float], None] = self.device.advance  # type: ignore[attr-defined]
        config = getattr(self.device, "config", None)
        step_s = float(getattr(config, "timestep_s", 1e-3))
        # aim at a sim time, so the physics' whole time steps never add up to a drift
        end_s = self.now_s() + seconds
        while (remaining := end_s - self.now_s()) > 0.5 * step_s:
            if stop.is_set():
                return False
            advance(max(min(self.slice_s, remaining), step_s))
            if self.on_slice is not None:
                self.on_slice()
        return not stop.is_set()


class SimTimeClock:
    """A realtime simulator's own clock: where its physics falls behind the wall clock (a loaded
    machine), the replay's plan waits for it, so the drift watchdog compares like with like."""

    def __init__(self, device: Device, poll_s: float = 0.004) -> None:
        self.device = device
        self.poll_s = poll_s

    def now_s(self) -> float:
        return float(self.device.sim_time_s)  # type: ignore[attr-defined]

    def sleep(self, seconds: float, stop: threading.Event) -> bool:
        end_s = self.now_s() + seconds
        # a simulator that stalls or is gone must not hold the replay for ever: at most four times
        # the time (and a second) on the wall clock
        wall_deadline_s = time.monotonic() + 4.0 * seconds + 1.0
        while (remaining := end_s - self.now_s()) > 0 and time.monotonic() < wall_deadline_s:
            if stop.wait(min(remaining, self.poll_s)):
                return False
        return not stop.is_set()


def clock_for(device: Device) -> PlaybackClock:
    """The fast clock for a non-realtime simulator, the simulator's own time for a realtime one,
    the wall clock for a real arm."""
    if hasattr(device, "advance") and not getattr(device, "realtime", True):
        return FastSimClock(device)
    if getattr(device, "simulated", False) and hasattr(device, "sim_time_s"):
        return SimTimeClock(device)
    return WallClock()


# -- events and results -------------------------------------------------------------------
EventKind = Literal["approach", "approach_done", "cycle_start", "step", "gripper", "gripper_done",
                    "cycle_done", "stopped", "failed", "drift", "rehearsal", "rehearsal_done", "done", "mode",
                    "scene"]


@dataclass(frozen=True)
class PlaybackEvent:
    kind: EventKind
    cycle: int                 # 0-based
    step: int                  # index into the steps, -1 where none
    time_s: float              # on the playback clock
    gripper_closed: bool | None = None
    message: str = ""
    mode: str | None = None    # "mode" events: the recorded grasp mode the replay enters


@dataclass(frozen=True)
class DriftReport:
    """Why the watchdog stopped a replay: where, by how much, and what it looks like."""

    step: int                    # the step being played (-1: the approach)
    time_s: float                # on the playback clock
    joint: str                   # the joint furthest off
    joint_drift_rad: float
    ee_drift_m: float
    cause: DriftCause            # blocked, off_plan, or commanded (another command reached the arm)
    reason: str
    planned_q_rad: tuple[float, ...]
    measured_q_rad: tuple[float, ...]
    obstacles: tuple[str, ...] = ()   # scene objects touching the arm when it was stopped (a simulator)

    def to_json(self) -> dict[str, object]:
        return {"step": self.step, "time_s": self.time_s, "joint": self.joint,
                "joint_drift_rad": self.joint_drift_rad, "ee_drift_m": self.ee_drift_m, "cause": self.cause,
                "reason": self.reason, "planned_q_rad": list(self.planned_q_rad),
                "measured_q_rad": list(self.measured_q_rad), "obstacles": list(self.obstacles)}


@dataclass
class PlaybackResult:
    cycles_done: int = 0
    stopped: bool = False
    failed: str | None = None
    arm_lost: bool = False               # failed because the device lost the arm (driver, simulator, master)
    max_step_error_rad: float = 0.0      # worst |q - recorded| when each step's time ran out
    step_errors_rad: list[float] = field(default_factory=list)
    drift: DriftReport | None = None     # set when the watchdog stopped the replay
    preflight: PreflightReport | None = None   # the check made before moving (None: not made)
    rehearsal: PlaybackResult | None = None    # the simulated run before a real arm's first replay
    max_joint_drift_rad: float = 0.0     # worst measured − planned the watchdog saw
    max_ee_drift_m: float = 0.0
    # per cycle: the grasp modes the replay went through (empty for recordings without modes)
    mode_sequences: list[list[str]] = field(default_factory=list)
    # steps whose recorded command entered the scene, replayed at the arm's measured pose instead
    steps_as_measured: int = 0

    @property
    def ok(self) -> bool:
        return self.failed is None and not self.stopped


class _StoppedError(Exception):
    pass


class _DriftError(Exception):
    def __init__(self, report: DriftReport) -> None:
        super().__init__(report.reason)
        self.report = report


class Player:
    """Plays demonstrations on one device. One playback at a time; stop() from any thread."""

    def __init__(self, device: Device, options: PlaybackOptions | None = None,
                 clock: PlaybackClock | None = None, scene: Scene | None = None) -> None:
        self.device = device
        # the scene the arm stands in (preflight, rehearsal): given, the simulator's own, or the
        # profile's default for an arm that cannot tell
        self.scene = scene
        self.options = options or PlaybackOptions()
        self.clock = clock or clock_for(device)
        self._stop = threading.Event()
        self._busy = threading.Lock()
        self._reserved = False   # reserve() took _busy for a play() that another thread will run
        self._plan: MotionPlan | None = None      # what the arm was told to do, for the watchdog
        self._plan_offset_s = 0.0                 # playback clock − device clock at the start
        self._step_index = -1
        self._last_sent_rad: FloatArray | None = None   # the replay's last target, against foreign commands
        self._gripper_closed = False                     # the replay's gripper state (what it holds)
        self._result: PlaybackResult | None = None
        self._fk: Callable[[FloatArray], FloatArray] | None = None
        self._model: RobotModel | None = None
        self._approach_via: FloatArray | None = None      # the pose the first approach goes by (preflight's)
        self._approach_lift: FloatArray | None = None     # the lift off the parts it starts with (preflight's)
        # (t, measured, planned) over the last ~0.3 s: what the drift judgement looks back on
        self._history: deque[tuple[float, FloatArray, FloatArray]] = deque(
            maxlen=max(2, int(round(DRIFT_WINDOW_S / self.options.watch_interval_s))))
        self._clearance: ClearanceModel | None = None      # built once per scene (coal geometry)
        self._clearance_scene: Scene | None = None
        self._rehearsed: set[tuple[str, int, float]] = set()  # demonstrations this arm has rehearsed
        self.last_rehearsal: Rehearsal | None = None         # its ghost trace, for the 3D view
        # called with each pose of the simulated twin while a rehearsal runs (on the playback
        # thread, at every slice of its physics), then once with None when it has ended
        self.rehearsal_observer: Callable[[FloatArray | None], None] | None = None

    @property
    def playing(self) -> bool:
        return self._busy.locked()

    def reserve(self) -> None:
        """Claim the player now for a play() that starts later on another thread.

        A stop() between the two then still counts: play() no longer clears it.
        """
        if not self._busy.acquire(blocking=False):
            raise RuntimeError("a playback is already running on this device")
        self._stop.clear()
        self._reserved = True

    def stop(self) -> None:
        """Stop now; the arm holds where it is. Safe from any thread, and when idle."""
        self._stop.set()
        try:
            self.device.stop()
        except Exception:
            pass  # a lost device cannot move either; the player still ends

    def gripper_travel_s(self) -> float:
        if self.options.gripper_settle_s is not None:
            return self.options.gripper_settle_s
        return self.device.profile.gripper.travel_time_s()

    def play(
        self,
        demo: Demonstration,
        cycles: int | None = 1,
        loop: Callable[[], bool] | None = None,
        on_event: Callable[[PlaybackEvent], None] | None = None,
        before_cycle: Callable[[int], None] | None = None,
    ) -> PlaybackResult:
        """Play (blocking, on the calling thread).

        cycles: how many times; None plays until ``loop()`` turns false at the end of a cycle
        (the teach machine's loop flag, which the operator may toggle while it plays).
        before_cycle(i) runs with the arm at the first pose before cycle i (scene resets).
        """
        if self._reserved:
            self._reserved = False          # reserve() already claimed it and cleared stop
        elif self._busy.acquire(blocking=False):
            self._stop.clear()
        else:
            raise RuntimeError("a playback is already running on this device")
        result = PlaybackResult()
        self._result = result
        emit = on_event or (lambda event: None)
        owned = False
        try:
            self._check(demo)
            if self.options.preflight:
                result.preflight = self._preflight(demo)
                first = result.preflight.first
                mended = self._as_the_arm_moved(demo) if first is not None and first.kind == "collision" else None
                if mended is not None:
                    # the recorded commands ran into the scene where the arm itself was stopped by it
                    # (the fingers pressed on the platform): replayed as the arm moved there
                    report = self._preflight(mended[0])
                    if report.first is None:
                        demo, result.preflight, result.steps_as_measured = mended[0], report, mended[1]
                        first = None
                if first is not None:
                    raise _PlaybackFailedError(f"preflight refused: {first.message()}")
            if self.options.rehearse_on_real_arm and is_real_arm(self.device):
                self._rehearse_once(demo, emit, result)
            self.device.arm_control.take(PLAYBACK)   # no live command reaches the arm from here on
            owned = True
            self._start_watch()
            cycle = 0
            while True:
                deferred = self._restore_scene(demo, cycle, emit)
                self._approach(demo, cycle, emit, first=cycle == 0)
                if deferred:
                    self._restore_scene(demo, cycle, emit, only=deferred)
                self._take_held_part(demo, cycle, emit)
                if before_cycle is not None:
                    before_cycle(cycle)
                self._cycle(demo, cycle, emit, result)
                cycle += 1
                result.cycles_done = cycle
                emit(PlaybackEvent("cycle_done", cycle - 1, len(demo.steps) - 1, self.clock.now_s()))
                more = (cycle < cycles) if cycles is not None else bool(loop and loop())
                if not more:
                    break
            emit(PlaybackEvent("done", cycle - 1, -1, self.clock.now_s()))
        except _DriftError as exc:
            result.drift = exc.report
            result.failed = f"drift watchdog: {exc.report.reason}"
            emit(PlaybackEvent("drift", result.cycles_done, exc.report.step, self.clock.now_s(),
                               message=exc.report.reason))
        except _StoppedError:
            result.stopped = True
            emit(PlaybackEvent("stopped", result.cycles_done, -1, self.clock.now_s(), message="stopped"))
        except DeviceError as exc:   # the arm went away mid-replay: its driver, its simulator, its master
            result.failed = f"the arm was lost: {exc}"
            result.arm_lost = True
            try:
                self.device.stop()      # a driver that answers again holds, rather than go on
            except Exception:
                pass
            emit(PlaybackEvent("failed", result.cycles_done, -1, self._time_now_s(), message=result.failed))
        except _PlaybackFailedError as exc:
            result.failed = str(exc)
            try:
                self.device.stop()
            except Exception:
                pass
            emit(PlaybackEvent("failed", result.cycles_done, -1, self.clock.now_s(), message=str(exc)))
        finally:
            if owned:
                self.device.arm_control.release(PLAYBACK)
            self._busy.release()
        return result

    # -- pieces --------------------------------------------------------------------------
    def _time_now_s(self) -> float:
        """The playback clock, or the wall clock where that clock was the lost arm's (a simulator)."""
        try:
            return self.clock.now_s()
        except DeviceError:
            return time.monotonic()

    def _check(self, demo: Demonstration) -> None:
        profile = self.device.profile
        if not demo.steps:
            raise _PlaybackFailedError("the demonstration holds no steps")
        if demo.info.robot != profile.name or tuple(demo.info.joint_names) != profile.arm_joints:
            raise _PlaybackFailedError(
                f"recorded for {demo.info.robot} {list(demo.info.joint_names)}, this arm is {profile.name} "
                f"{list(profile.arm_joints)}")
        if not self.device.connected:
            raise _PlaybackFailedError("the arm is not connected")

    # -- the drift watchdog -----------------------------------------------------------------
    def _watching(self) -> bool:
        return self.device.tracks_motion and (self.options.drift_joint_rad is not None
                                              or self.options.drift_ee_m is not None)

    def _start_watch(self) -> None:
        state = self.device.state()
        self._plan = MotionPlan.hold(self.clock.now_s(), state.q_rad)
        self._step_index = -1
        self._history.clear()
        self._kinematics()

    def _kinematics(self) -> RobotModel | None:
        """The arm's kinematic model, loaded once: the drift in Cartesian terms, the lift off the
        parts, the part a first step holds. None for a profile without one (joints only)."""
        if self._model is None:
            try:
                from handteach.robot.kinematics import RobotModel

                self._model = RobotModel(self.device.profile)
                self._fk = self._model.frame_position
            except Exception:
                self._model, self._fk = None, None
        return self._model

    def _planned(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        assert self._plan is not None
        p, v, _ = self._plan.sample(t_s)
        return p, v

    def _check_drift(self) -> None:
        if self._plan is None or not self._watching():
            return
        state = self.device.state()
        _raise_if_lost(state)
        if state.age_s > self.options.drift_lag_s:
            return   # a late or frozen joint state tells nothing of the plan (it is lost past the device's timeout)
        t = self.clock.now_s()
        q = state.q_rad
        # the plan point nearest the measured state within the allowed lag
        candidates = [self._planned(t - self.options.drift_lag_s * k / 4)[0] for k in range(5)]
        planned = min(candidates, key=lambda p: float(np.max(np.abs(q - p))))
        off = np.abs(q - planned)
        j = int(np.argmax(off))
        joint_drift = float(off[j])
        ee_drift = 0.0
        if self._fk is not None and self.options.drift_ee_m is not None:
            ee_drift = float(np.linalg.norm(self._fk(q) - self._fk(planned)))
        self._history.append((t, q.copy(), candidates[0].copy()))   # progress is judged on the plan itself
        result = self._result
        if result is not None:
            result.max_joint_drift_rad = max(result.max_joint_drift_rad, joint_drift)
            result.max_ee_drift_m = max(result.max_ee_drift_m, ee_drift)
        over_joint = self.options.drift_joint_rad is not None and joint_drift > self.options.drift_joint_rad
        over_ee = self.options.drift_ee_m is not None and ee_drift > self.options.drift_ee_m
        if not (over_joint or over_ee):
            return
        try:
            self.device.stop()          # hold where it is, before anything else
        except Exception:
            pass
        name = self.device.profile.arm_joints[j]
        # what the arm did lately against the plan: a blocked arm makes little of the plan's
        # motion; a slipping or weak controller moves by itself, or along the plan but not as planned
        t_then, q_then, planned_then = self._history[0] if self._history else (t, q, candidates[0])
        judgement = judge_drift(self.device.profile.arm_joints, j, t - t_then, q - q_then, candidates[0] - planned_then)
        what = (f"{name} off the plan by {joint_drift:.3f} rad, the end effector by {ee_drift * 1000:.0f} mm "
                f"(limits {self.options.drift_joint_rad or float('nan'):.3f} rad, "
                f"{(self.options.drift_ee_m or float('nan')) * 1000:.0f} mm); {judgement.detail}")
        cause: DriftCause = judgement.cause
        obstacles = self._objects_in_the_way()
        if self._commanded_elsewhere():
            cause = "commanded"
            reason = (f"another command reached the arm during the replay (live control, or another program "
                      f"commanding it): {what}; stopped and holding")
        elif obstacles:
            cause = "blocked"
            reason = (f"the arm was pushed or blocked by {', '.join(repr(o) for o in obstacles)}: {what}; "
                      "stopped and holding")
        elif cause == "blocked":
            reason = f"the arm is blocked (a collision or an obstacle holding it): {what}; stopped and holding"
        else:
            reason = f"the arm does not follow the plan (a slipping or saturated controller?): {what}; stopped"
        raise _DriftError(DriftReport(self._step_index, t, name, joint_drift, ee_drift, cause, reason,
                                      tuple(float(v) for v in planned), tuple(float(v) for v in q),
                                      tuple(obstacles)))

    def _objects_in_the_way(self) -> list[str]:
        """Scene objects touching the arm now, but the one the closed gripper holds (where the
        backend can tell: a simulator)."""
        try:
            contacts = self.device.arm_contacts()
            held = {name for name in contacts if self._gripper_closed
                    and int(getattr(self.device, "finger_contacts", lambda _n: 0)(name)) >= 2}
        except Exception:
            return []
        return sorted(name for name in contacts if name not in held)

    def _commanded_elsewhere(self) -> bool:
        """Whether the arm's last command is not the replay's own (where the backend can tell)."""
        reader = getattr(self.device, "last_command_target", None)
        if reader is None or self._last_sent_rad is None:
            return False
        try:
            target = reader()
        except Exception:
            return False
        return target is not None and float(np.max(np.abs(np.asarray(target) - self._last_sent_rad))) > 1e-6

    def _rehearse_once(self, demo: Demonstration, emit: Callable[[PlaybackEvent], None],
                       result: PlaybackResult) -> None:
        """The first replay of a demonstration on a real arm: the simulated twin plays it first."""
        key = (demo.info.created_utc, len(demo.steps), demo.steps[-1].t_s)
        if key in self._rehearsed:
            return
        emit(PlaybackEvent("rehearsal", 0, -1, self.clock.now_s(), message="rehearsing in simulation…"))
        from dataclasses import replace

        observer = self.rehearsal_observer
        try:
            rehearsal = rehearse(demo, self.device, self.scene or getattr(self.device, "scene", None),
                                 replace(self.options, preflight=False),
                                 on_pose=(lambda _t, q: observer(q)) if observer is not None else None,
                                 stop=self._stop, approach_via_rad=self._approach_via)
        finally:
            if observer is not None:
                observer(None)     # the ghost goes with the rehearsal, whatever its end
        self.last_rehearsal = rehearsal
        result.rehearsal = rehearsal.result
        if self._stop.is_set():
            raise _StoppedError
        if not rehearsal.ok:
            raise _PlaybackFailedError(f"the rehearsal in simulation failed: {rehearsal.result.failed}; "
                                       "the arm did not move")
        self._rehearsed.add(key)
        emit(PlaybackEvent("rehearsal_done", 0, -1, self.clock.now_s(), message=rehearsal.verdict()))

    def _as_the_arm_moved(self, demo: Demonstration) -> tuple[Demonstration, int] | None:
        """demo with every step whose command (or the way to it) enters the scene taken at the pose
        the arm measurably held then, where that pose is clear: a live command pressing the fingers
        into the platform left the arm on its surface, and the replay goes where the arm went.
        (demonstration, steps replaced), or None where no step can be so mended."""
        from dataclasses import replace

        from handteach.teach.preflight import interpolated

        model = self._clearance
        if model is None:
            return None
        profile = self.device.profile

        def clear(q: FloatArray) -> bool:
            return bool(np.all(model.distances_m(q) >= model.required_m - 1e-9))

        steps = list(demo.steps)
        q = [profile.clip(step.q_rad) for step in steps]
        into_scene = {i for i in range(len(steps)) if not clear(q[i])}
        into_scene |= {j for i in range(1, len(steps)) if i not in into_scene
                       and not all(clear(pose) for pose in interpolated(q[i - 1], q[i], 0.02)) for j in (i - 1, i)}
        mended = 0
        for i in sorted(into_scene):
            measured = steps[i].measured_q_rad
            if measured is not None and clear(profile.clip(measured)):
                steps[i] = replace(steps[i], q_rad=profile.clip(np.asarray(measured, dtype=float)))
                mended += 1
        return (Demonstration(demo.info, steps), mended) if mended else None

    def _preflight(self, demo: Demonstration) -> PreflightReport:
        """The demonstration against the arm as it is now (limits, measured pose) and its scene."""
        from handteach.robot.scene import load_scene

        profile = self.device.profile
        scene = self.scene if self.scene is not None else getattr(self.device, "scene", None)
        if scene is None:
            try:
                scene = load_scene(profile.default_scene)
            except (FileNotFoundError, ValueError):
                scene = None
        if scene is not None and demo.info.layout and self._sets_out_layout():
            scene = laid_out(scene, demo.info.layout)     # checked against the scene it will be set out as
        if scene != self._clearance_scene:
            self._clearance = None                       # built for other obstacles
            self._clearance_scene = scene
        checks = PreflightOptions(clearance_m=self.options.clearance_m, approach_time_s=self.options.approach_time_s,
                                  approach_speed_rad_s=self.options.approach_speed_rad_s)
        if self._clearance is None:
            try:
                self._clearance = ClearanceModel(profile, scene, checks.clearance_m)
            except Exception:
                self._clearance = None      # no collision model for this arm: limits and approach only
                checks = PreflightOptions(clearance_m=checks.clearance_m, approach_time_s=checks.approach_time_s,
                                          approach_speed_rad_s=checks.approach_speed_rad_s, check_collisions=False)
        measured = self.device.state().q_rad
        self._approach_via = None
        self._approach_lift = self._lift_off()
        if self._approach_lift is not None:
            measured = self._approach_lift      # the approach proper starts above the parts
        report = preflight(demo, profile, scene, measured, checks, self._clearance)
        blocked = report.first
        if blocked is not None and blocked.kind == "approach" and blocked.detail.startswith(APPROACH_BLOCKED):
            # the arm stands where the straight way runs through the scene (its fingers on the platform
            # it picked from): it goes by its home pose, if that way is clear
            home = np.asarray(profile.home_rad, dtype=float)
            by_home = preflight(demo, profile, scene, measured, checks, self._clearance, via_rad=home)
            if not (by_home.first is not None and by_home.first.kind == "approach"):
                self._approach_via = home
                return by_home
        return report

    def _lift_off(self) -> FloatArray | None:
        """Where the arm stands among the parts (touching one, or one between its fingers: P pressed
        while the live hand was picking), the pose LIFT_OFF_M straight above: the approach starts by
        lifting the fingers off, as an operator would, rather than sweeping them through the parts.
        None where it stands clear, or the lift is out of reach. Needs the simulator's contacts and
        object poses."""
        from handteach.robot.ik import solve_ik, solve_pose_ik
        from handteach.robot.kinematics import pitch_of

        model = self._kinematics()
        if model is None or not self.device.simulated:
            return None
        q = np.asarray(self.device.state().q_rad, dtype=float)
        T = model.frame_pose(q)
        try:
            touching = bool(self.device.arm_contacts())
            near = any(float(np.linalg.norm(np.asarray(position_m) - T[:3, 3])) <= NEAR_PART_M
                       for position_m, _ in self.device.movable_object_poses().values())
        except Exception:
            return None
        if not (touching or near):
            return None
        T_up = T.copy()
        T_up[2, 3] += LIFT_OFF_M
        if model.dof >= 6:
            q_up, error_m, _ = solve_pose_ik(model, T_up, q)
        else:
            q_up, error_m = solve_ik(model, T_up[:3, 3], q, pitch_rad=pitch_of(T[:3, :3]))
        return q_up if error_m <= LIFT_OFF_ERROR_M else None

    def _wait(self, seconds: float) -> None:
        if not self._watching():
            if not self.clock.sleep(seconds, self._stop):
                raise _StoppedError
            return
        # whole slices: a clock may not advance by less than its own step (the simulator's)
        slices = max(1, int(np.ceil(max(seconds, 0.0) / self.options.watch_interval_s)))
        for _ in range(slices):
            if not self.clock.sleep(seconds / slices, self._stop):
                raise _StoppedError
            self._check_drift()

    def _move(self, q: FloatArray, moving_time_s: float) -> float:
        if self._stop.is_set():
            raise _StoppedError
        t = self.clock.now_s()
        report = self.device.move_to(q, moving_time_s, blocking=False)
        if not report.sent:
            raise _PlaybackFailedError(f"the arm refused a recorded pose: {report.refused_reason}")
        self._last_sent_rad = np.asarray(report.sent_rad, dtype=float)
        if self._plan is not None and report.sent_rad is not None:
            profile = self.device.profile
            p0, v0, a0 = self._plan.sample(t)
            self._plan = plan_within_limits(t, p0, v0, a0, report.sent_rad, report.moving_time_s,
                                            profile.velocity_rad_s, profile.acceleration_rad_s2,
                                            profile.lower_rad, profile.upper_rad)
        return report.moving_time_s

    def _set_gripper(self, closed: bool) -> None:
        if self._stop.is_set():
            raise _StoppedError
        self._gripper_closed = closed
        if closed:
            self.device.close_gripper(blocking=False)
        else:
            self.device.open_gripper(blocking=False)

    def _wait_until(self, deadline_s: float) -> None:
        """Wait until the playback clock reads deadline_s (the watchdog looks on meanwhile)."""
        remaining_s = deadline_s - self.clock.now_s()
        if remaining_s > 0.0:
            self._wait(remaining_s)
        elif self._watching():
            self._check_drift()

    def _gripper_wait_s(self, demo: Demonstration, index: int) -> float:
        """Recorded timing: how long to wait after a gripper change at step index — the fingers'
        travel time less the time the recording itself stood still at that pose afterwards."""
        steps = demo.steps
        still_until = steps[index].t_s
        for step in steps[index + 1:]:
            if (step.gripper_closed != steps[index].gripper_closed
                    or float(np.max(np.abs(step.q_rad - steps[index].q_rad))) > self.options.start_tolerance_rad):
                break
            still_until = step.t_s
        recorded_still_s = (still_until - steps[index].t_s) / self.options.speed_scale
        return max(self.gripper_travel_s() - recorded_still_s, 0.0)

    def _error_to(self, q: FloatArray) -> float:
        return float(np.max(np.abs(self.device.state().q_rad - self.device.profile.clip(q))))

    def _settle(self, q: FloatArray, timeout_s: float) -> bool:
        """Wait until the arm is within the start tolerance of q (or the timeout passes)."""
        poll_s = 0.02
        waited = 0.0
        while self._error_to(q) > self.options.start_tolerance_rad:
            if waited >= timeout_s:
                return False
            self._wait(poll_s)
            waited += poll_s
        return True

    def _restore_scene(self, demo: Demonstration, cycle: int, emit: Callable[[PlaybackEvent], None],
                       only: list[str] | None = None) -> list[str]:
        """On a simulator, the movable objects go back where the demonstration found them (its first
        step's poses): a replay right after recording finds the cube where it was picked, not where
        it was put down. They wait far off the arm's way while it approaches and are put back once
        it stands at the first pose, beside them as when it was recorded (put back first, a loop's
        return from the destination swept through the cube: the approach's check leaves the parts
        out, the hand touches them); returns their names, for the call with ``only`` after the
        approach. A part the first step holds is left to :meth:`_take_held_part` (put back in the
        air, it would fall)."""
        if only is None and demo.info.layout and self._sets_out_layout():
            # a generated episode's scene: its fixed parts (a moved platform, destination) where it had them
            self.device.set_out_fixed_objects({name: (pose.position_m, pose.quaternion_xyzw)
                                               for name, pose in demo.info.layout.items()})
        if not (self.options.restore_objects and self.device.simulated) or not demo.steps[0].objects:
            return []
        held = self._parts_held_at_start(demo)
        if only is None:
            # every part out of the arm's way while it approaches, each at a place of its own
            away = [name for name in demo.steps[0].objects if self._movable(name)]
            self.device.restore_objects({name: (np.array(PARTS_AWAY_M) + [k, 0.0, 0.0],
                                                np.array([0.0, 0.0, 0.0, 1.0])) for k, name in enumerate(away)},
                                        clearance_m=None)
            return [name for name in away if name not in held]
        poses = {name: (pose.position_m, pose.quaternion_xyzw) for name, pose in demo.steps[0].objects.items()
                 if name in only}
        # the arm stands where the recording had it beside them: nothing to keep clear of
        self.device.restore_objects(poses, clearance_m=None)
        if poses:
            emit(PlaybackEvent("scene", cycle, -1, self.clock.now_s(),
                               message="put back where the demonstration found them: " + ", ".join(poses)))
        return []

    def _movable(self, name: str) -> bool:
        """A part the arm can move (it has a mass in the scene); any recorded part where no scene is known."""
        scene = self.scene if self.scene is not None else getattr(self.device, "scene", None)
        if scene is None:
            return True
        return any(obj.name == name and obj.mass_kg > 0 for obj in scene.objects)

    def _parts_held_at_start(self, demo: Demonstration) -> list[str]:
        """The movable parts between the fingers at the first step of a recording begun mid-carry
        (gripper closed, the part's recorded pose at the gripper as measured), where a simulator
        puts them back."""
        step = demo.steps[0]
        model = self._kinematics()
        if not (step.gripper_closed and step.objects and model is not None and self._sets_out_layout()):
            return []
        gripper_m = model.frame_position(_measured_or_commanded(step))
        return [name for name, pose in step.objects.items() if self._movable(name)
                and float(np.linalg.norm(np.asarray(pose.position_m) - gripper_m)) <= HELD_PART_M]

    def _held_where_the_gripper_is(self, demo: Demonstration, names: list[str]) -> dict[str, tuple[FloatArray,
                                                                                                  FloatArray]]:
        """The held parts' poses with the gripper where it stands now: as the first step had them
        against the gripper then (the recorded command ran ahead of the arm by its moving time)."""
        from handteach.teach.modes import pose_matrix
        from handteach.vision.markers import quaternion_xyzw

        assert self._model is not None
        step = demo.steps[0]
        gripper_now = self._model.frame_pose(self.device.state().q_rad)
        gripper_then = self._model.frame_pose(_measured_or_commanded(step))
        poses: dict[str, tuple[FloatArray, FloatArray]] = {}
        for name in names:
            recorded = step.objects[name]
            T = gripper_now @ np.linalg.inv(gripper_then) @ pose_matrix(recorded.position_m, recorded.quaternion_xyzw)
            poses[name] = (T[:3, 3].copy(), quaternion_xyzw(T[:3, :3]))
        return poses

    def _sets_out_layout(self) -> bool:
        """Whether this replay sets out a recording's layout (a simulator that restores its scene)."""
        return bool(self.options.restore_objects and self.device.simulated)

    def _approach(self, demo: Demonstration, cycle: int, emit: Callable[[PlaybackEvent], None],
                  first: bool) -> None:
        step = demo.steps[0]
        q0 = step.q_rad
        # the first approach is the long Seed-B move; loop returns take at least a step's time
        base_s = self.options.approach_time_s if first else self.options.step_time_s / self.options.speed_scale
        via = self._approach_via if first else None
        lift = self._approach_lift if first else None
        legs = [*([] if lift is None else [lift]), *([] if via is None else [via]), q0]
        start = self.device.state()
        moving_times_s, here = [], start.q_rad
        for target in legs:
            distance = float(np.max(np.abs(here - self.device.profile.clip(target))))
            least_s = LIFT_OFF_TIME_S if target is lift else base_s
            moving_times_s.append(max(least_s, distance / self.options.approach_speed_rad_s))
            here = self.device.profile.clip(target)
        self._step_index = -1
        by = ("" if lift is None else ", lifted off the parts first,") + ("" if via is None else " by its home pose")
        emit(PlaybackEvent("approach", cycle, 0, self.clock.now_s(), step.gripper_closed,
                           f"to the first pose{by} in {sum(moving_times_s):.1f} s"))
        # a recording that starts holding the part: the fingers come open and close on it at the first
        # pose; fingers closed now (on a part the live hand held) open before the arm leaves, so they
        # let it go where it is rather than drag it along
        self._set_gripper(False)
        if start.gripper_width_m < self.device.profile.gripper.open_width_m - GRIPPER_OPEN_SLACK_M:
            self._wait(self.gripper_travel_s())
        for target, moving_time_s in zip(legs, moving_times_s, strict=True):
            planned = self._move(target, moving_time_s)
            self._wait(max(planned, self.gripper_travel_s()))
            if not self._settle(target, self.options.settle_timeout_s):
                off = np.abs(self.device.state().q_rad - self.device.profile.clip(target))
                touching = self._objects_in_the_way()
                raise _PlaybackFailedError(
                    f"the arm did not come within {self.options.start_tolerance_rad:.3f} rad of the "
                    f"{'first pose' if target is q0 else 'lift-off' if target is lift else 'home pose'} "
                    f"(off by {float(np.max(off)):.3f} rad on {self.device.profile.arm_joints[int(np.argmax(off))]}"
                    + (f", touching {', '.join(repr(o) for o in touching)}" if touching else "")
                    + "); playback not started")
        emit(PlaybackEvent("approach_done", cycle, 0, self.clock.now_s(), step.gripper_closed))

    def _take_held_part(self, demo: Demonstration, cycle: int, emit: Callable[[PlaybackEvent], None]) -> None:
        """A recording made from the middle of a carry starts with the gripper closed: having come open
        to the first pose, it closes there. On a simulator the held part is put back between the open
        fingers first and kept there until both fingers touch it (in the air it would fall meanwhile)."""
        step = demo.steps[0]
        if not step.gripper_closed:
            return
        held = self._parts_held_at_start(demo)
        poses = self._held_where_the_gripper_is(demo, held) if held else {}
        if poses:
            emit(PlaybackEvent("scene", cycle, 0, self.clock.now_s(),
                               message="put back between the fingers: " + ", ".join(held)))
        emit(PlaybackEvent("gripper", cycle, 0, self.clock.now_s(), True))
        self._set_gripper(True)
        travel_s = self.gripper_travel_s()
        slices = max(1, int(np.ceil(travel_s / self.options.watch_interval_s)))
        for _ in range(slices):
            loose = {name: pose for name, pose in poses.items()
                     if int(getattr(self.device, "finger_contacts", lambda _n: 0)(name)) < 2}
            if loose:
                self.device.restore_objects(loose, clearance_m=None)
            self._wait(travel_s / slices)
        emit(PlaybackEvent("gripper_done", cycle, 0, self.clock.now_s(), True))

    def _cycle(self, demo: Demonstration, cycle: int, emit: Callable[[PlaybackEvent], None],
               result: PlaybackResult) -> None:
        steps = demo.steps
        emit(PlaybackEvent("cycle_start", cycle, 0, self.clock.now_s(), steps[0].gripper_closed))
        gripper_closed = steps[0].gripper_closed
        modes: list[str] = []
        result.mode_sequences.append(modes)

        def enter_mode(index: int) -> None:
            mode = steps[index].mode
            if mode is not None and (not modes or modes[-1] != mode):
                modes.append(mode)
                emit(PlaybackEvent("mode", cycle, index, self.clock.now_s(), steps[index].gripper_closed,
                                   message=mode, mode=mode))

        enter_mode(0)
        path = waypoint_indices(demo, self.options.waypoint_spacing_rad)
        recorded = self.options.timing == "recorded"
        # recorded timing: step i goes at its recorded time after the cycle's start (plus what the
        # gripper waits added), so the calls' own time never adds up to a slower replay
        timeline_start_s = self.clock.now_s() - steps[0].t_s / self.options.speed_scale
        for previous, i in zip(path, path[1:], strict=False):
            step = steps[i]
            if recorded:
                interval_s = max(step.t_s - steps[previous].t_s, self.options.min_step_time_s)
                moving_time_s = max(interval_s, self.options.recorded_moving_time_s) / self.options.speed_scale
                # each step goes when it was recorded, even where the device stretched the last move
                self._wait_until(timeline_start_s + step.t_s / self.options.speed_scale)
            else:
                moving_time_s = self.options.step_time_s / self.options.speed_scale
            self._step_index = i
            emit(PlaybackEvent("step", cycle, i, self.clock.now_s(), step.gripper_closed))
            planned = self._move(step.q_rad, moving_time_s)
            if not recorded:
                self._wait(planned)
            if step.gripper_closed != gripper_closed:
                # grasp/release where the hand did it: at this step's pose, the arm arrived there
                paused_at_s = self.clock.now_s()
                self._settle(step.q_rad, self.options.settle_timeout_s)
                error = self._error_to(step.q_rad)
                emit(PlaybackEvent("gripper", cycle, i, self.clock.now_s(), step.gripper_closed))
                self._set_gripper(step.gripper_closed)
                # the recording holds the time the hand waited for the fingers; a sparse one does not
                self._wait(self._gripper_wait_s(demo, i) if recorded else self.gripper_travel_s())
                timeline_start_s += self.clock.now_s() - paused_at_s
                gripper_closed = step.gripper_closed
                emit(PlaybackEvent("gripper_done", cycle, i, self.clock.now_s(), step.gripper_closed))
            else:
                error = self._error_to(step.q_rad)
            # the mode is entered where the recording entered it: after the step's gripper change
            enter_mode(i)
            result.step_errors_rad.append(error)
            result.max_step_error_rad = max(result.max_step_error_rad, error)
        if recorded:
            # the commands ran a moving time ahead of the arm, as live: the cycle ends once it arrived
            self._settle(steps[path[-1]].q_rad, self.options.settle_timeout_s)


class _PlaybackFailedError(Exception):
    pass


def _raise_if_lost(state: DeviceState) -> None:
    """A device that says it lost the arm ends the replay with its reason (not as drift)."""
    if state.error or not state.connected:
        raise DeviceError(state.error or "it is not connected any more")


def _measured_or_commanded(step: DemoStep) -> FloatArray:
    """Where the arm stood at a step: its measured joints where recorded, else the command."""
    return step.measured_q_rad if step.measured_q_rad is not None else step.q_rad


def laid_out(scene: Scene, layout: dict[str, ObjectPose]) -> Scene:
    """The scene with its objects where a recording's layout set them out (the others as in the file)."""
    from handteach.robot.object_pose import ObjectPoseReading
    from handteach.teach.adapt import scene_at

    return scene_at(scene, {name: ObjectPoseReading(pose.position_m, pose.quaternion_xyzw, 0.0, source="recording")
                            for name, pose in layout.items()})


# -- rehearsal --------------------------------------------------------------------------------
@dataclass
class Rehearsal:
    """A replay run first on the simulated twin of the connected arm, on the fast clock."""

    result: PlaybackResult
    trace_t_s: list[float] = field(default_factory=list)     # sim time of each traced pose
    trace_q_rad: list[FloatArray] = field(default_factory=list)  # the ghost's poses, for the 3D view

    @property
    def ok(self) -> bool:
        return self.result.ok

    def verdict(self) -> str:
        """One line for the operator: how the simulated twin did."""
        result = self.result
        if result.stopped:
            return "rehearsal in simulation stopped"
        if not result.ok:
            return f"rehearsal in simulation failed: {result.failed}"
        sim_s = self.trace_t_s[-1] - self.trace_t_s[0] if len(self.trace_t_s) >= 2 else 0.0
        return (f"rehearsal in simulation ok ({len(result.step_errors_rad)} steps, {sim_s:.1f} s simulated, "
                f"worst step error {result.max_step_error_rad:.3f} rad)")


def is_real_arm(device: Device) -> bool:
    """A device that moves hardware: everything but the simulators and the no-arm device."""
    return not getattr(device, "simulated", False) and device.tracks_motion


def rehearse(demo: Demonstration, device: Device, scene: object | None = None,
             options: PlaybackOptions | None = None, trace_every_s: float = 0.05,
             on_pose: Callable[[float, FloatArray], None] | None = None,
             stop: threading.Event | None = None, approach_via_rad: FloatArray | None = None) -> Rehearsal:
    """Play demo once in the simulator (fast clock), from the connected arm's measured pose and with
    its profile, before the real arm moves. scene: the connected scene (a Scene or a name).
    approach_via_rad: the pose the real arm's approach goes by (its preflight's choice; a real arm
    does not lift off first: that takes the simulator's contacts).

    on_pose(sim time, q) gets the twin's pose after every slice of its physics (the ghost in the
    3D view); stop, once set, ends the rehearsal at its next slice."""
    from handteach.devices.sim import SimDevice

    twin = SimDevice(device.profile, scene=scene, realtime=False)  # type: ignore[arg-type]
    twin.connect()
    try:
        twin.set_joint_positions_now(device.state().q_rad)
        rehearsal = Rehearsal(PlaybackResult())
        next_trace = [0.0]

        def trace() -> None:
            state = twin.state()
            if state.time_s >= next_trace[0]:
                rehearsal.trace_t_s.append(float(state.time_s))
                rehearsal.trace_q_rad.append(state.q_rad.copy())
                next_trace[0] = state.time_s + trace_every_s

        def after_slice() -> None:
            trace()
            if on_pose is not None:
                state = twin.state()
                on_pose(float(state.time_s), state.q_rad.copy())
            if stop is not None and stop.is_set():
                player.stop()

        player = Player(twin, options, clock=FastSimClock(twin, on_slice=after_slice))
        player._approach_via = approach_via_rad
        rehearsal.result = player.play(demo, cycles=1, on_event=lambda _event: trace())
        return rehearsal
    finally:
        twin.disconnect()
