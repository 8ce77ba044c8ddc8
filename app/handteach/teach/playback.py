"""Replaying a demonstration on any Device, as Seed B did.

1. Approach: one blocking move to the first recorded pose with a long moving time (3 s by
   default, 2–10 s) and the first gripper state. When the arm is far away the move is
   stretched so no joint exceeds ``approach_speed_rad_s``; the steps start only once the
   arm is within ``start_tolerance_rad`` of the first pose.
2. Steps: each recorded pose with the same moving time (0.6 s by default; Seed B used
   0.5–0.7 s), or with the recorded time between steps ("as recorded"). A change of the
   gripper state is carried out after the arm has reached that step's pose, in order.
3. Loop: back to the first pose and again, while looping is on.

``stop()`` may be called from any thread: the player stops at once and the arm holds where
it is. Time passes through a :class:`PlaybackClock`, so the same player runs on a worker
thread against a wall-clock arm and inline against the simulator's fast clock.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from handteach.devices.base import Device, FloatArray
from handteach.teach.demonstration import Demonstration

Timing = Literal["fixed", "recorded"]


@dataclass(frozen=True)
class PlaybackOptions:
    approach_time_s: float = 3.0         # Seed B: a long first move (2–10 s), so nobody is surprised
    step_time_s: float = 0.6             # Seed B: 0.5–0.7 s per recorded step
    timing: Timing = "fixed"             # "recorded": keep the recorded time between steps
    approach_speed_rad_s: float = 0.5    # a far arm approaches no faster than this (any joint)
    start_tolerance_rad: float = 0.02    # the steps start only this close to the first pose
    settle_timeout_s: float = 3.0        # how long to wait for the arm to come within tolerance
    gripper_settle_s: float | None = None  # wait after a gripper change; None: full travel time
    min_step_time_s: float = 0.02        # "recorded" timing: floor for steps recorded in a burst
    # Steps closer than this (max over joints) to the last kept one, with the same gripper
    # state, are merged. A live recording holds a step per camera frame (30 Hz); replayed at
    # Seed B's 0.6 s a step it would run 18x slower than shown. None: every step is played.
    waypoint_spacing_rad: float | None = None

    def __post_init__(self) -> None:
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

    def __init__(self, device: Device, slice_s: float = 0.05) -> None:
        self.device = device
        self.slice_s = slice_s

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
        return not stop.is_set()


def clock_for(device: Device) -> PlaybackClock:
    """The fast clock for a non-realtime simulator, the wall clock for everything else."""
    if hasattr(device, "advance") and not getattr(device, "realtime", True):
        return FastSimClock(device)
    return WallClock()


# -- events and results -------------------------------------------------------------------
EventKind = Literal["approach", "approach_done", "cycle_start", "step", "gripper", "gripper_done",
                    "cycle_done", "stopped", "failed", "done", "mode"]


@dataclass(frozen=True)
class PlaybackEvent:
    kind: EventKind
    cycle: int                 # 0-based
    step: int                  # index into the steps, -1 where none
    time_s: float              # on the playback clock
    gripper_closed: bool | None = None
    message: str = ""
    mode: str | None = None    # "mode" events: the recorded grasp mode the replay enters


@dataclass
class PlaybackResult:
    cycles_done: int = 0
    stopped: bool = False
    failed: str | None = None
    max_step_error_rad: float = 0.0      # worst |q - recorded| when each step's time ran out
    step_errors_rad: list[float] = field(default_factory=list)
    # per cycle: the grasp modes the replay went through (empty for recordings without modes)
    mode_sequences: list[list[str]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.failed is None and not self.stopped


class _StoppedError(Exception):
    pass


class Player:
    """Plays demonstrations on one device. One playback at a time; stop() from any thread."""

    def __init__(self, device: Device, options: PlaybackOptions | None = None,
                 clock: PlaybackClock | None = None) -> None:
        self.device = device
        self.options = options or PlaybackOptions()
        self.clock = clock or clock_for(device)
        self._stop = threading.Event()
        self._busy = threading.Lock()
        self._reserved = False   # reserve() took _busy for a play() that another thread will run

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
        emit = on_event or (lambda event: None)
        try:
            self._check(demo)
            cycle = 0
            while True:
                self._approach(demo, cycle, emit, first=cycle == 0)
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
        except _StoppedError:
            result.stopped = True
            emit(PlaybackEvent("stopped", result.cycles_done, -1, self.clock.now_s(), message="stopped"))
        except _PlaybackFailedError as exc:
            result.failed = str(exc)
            try:
                self.device.stop()
            except Exception:
                pass
            emit(PlaybackEvent("failed", result.cycles_done, -1, self.clock.now_s(), message=str(exc)))
        finally:
            self._busy.release()
        return result

    # -- pieces --------------------------------------------------------------------------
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

    def _wait(self, seconds: float) -> None:
        if not self.clock.sleep(seconds, self._stop):
            raise _StoppedError

    def _move(self, q: FloatArray, moving_time_s: float) -> float:
        if self._stop.is_set():
            raise _StoppedError
        report = self.device.move_to(q, moving_time_s, blocking=False)
        if not report.sent:
            raise _PlaybackFailedError(f"the arm refused a recorded pose: {report.refused_reason}")
        return report.moving_time_s

    def _set_gripper(self, closed: bool) -> None:
        if self._stop.is_set():
            raise _StoppedError
        if closed:
            self.device.close_gripper(blocking=False)
        else:
            self.device.open_gripper(blocking=False)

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

    def _approach(self, demo: Demonstration, cycle: int, emit: Callable[[PlaybackEvent], None],
                  first: bool) -> None:
        step = demo.steps[0]
        q0 = step.q_rad
        distance = float(np.max(np.abs(self.device.state().q_rad - self.device.profile.clip(q0))))
        # the first approach is the long Seed-B move; loop returns take at least a step's time
        base_s = self.options.approach_time_s if first else self.options.step_time_s
        moving_time_s = max(base_s, distance / self.options.approach_speed_rad_s)
        emit(PlaybackEvent("approach", cycle, 0, self.clock.now_s(), step.gripper_closed,
                           f"to the first pose in {moving_time_s:.1f} s"))
        self._set_gripper(step.gripper_closed)
        planned = self._move(q0, moving_time_s)
        self._wait(max(planned, self.gripper_travel_s()))
        if not self._settle(q0, self.options.settle_timeout_s):
            raise _PlaybackFailedError(
                f"the arm did not come within {self.options.start_tolerance_rad:.3f} rad of the first pose "
                f"(off by {self._error_to(q0):.3f} rad); playback not started")
        emit(PlaybackEvent("approach_done", cycle, 0, self.clock.now_s(), step.gripper_closed))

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
        for previous, i in zip(path, path[1:], strict=False):
            step = steps[i]
            if self.options.timing == "recorded":
                moving_time_s = max(step.t_s - steps[previous].t_s, self.options.min_step_time_s)
            else:
                moving_time_s = self.options.step_time_s
            emit(PlaybackEvent("step", cycle, i, self.clock.now_s(), step.gripper_closed))
            planned = self._move(step.q_rad, moving_time_s)
            # the recorded time is kept even if the device had to stretch the move
            self._wait(planned if self.options.timing == "fixed" else moving_time_s)
            if step.gripper_closed != gripper_closed:
                # grasp/release where the hand did it: at this step's pose, arm at rest
                self._settle(step.q_rad, self.options.settle_timeout_s)
                error = self._error_to(step.q_rad)
                emit(PlaybackEvent("gripper", cycle, i, self.clock.now_s(), step.gripper_closed))
                self._set_gripper(step.gripper_closed)
                self._wait(self.gripper_travel_s())
                gripper_closed = step.gripper_closed
                emit(PlaybackEvent("gripper_done", cycle, i, self.clock.now_s(), step.gripper_closed))
            else:
                error = self._error_to(step.q_rad)
            # the mode is entered where the recording entered it: after the step's gripper change
            enter_mode(i)
            result.step_errors_rad.append(error)
            result.max_step_error_rad = max(result.max_step_error_rad, error)


class _PlaybackFailedError(Exception):
    pass
