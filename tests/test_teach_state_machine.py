"""The teach state machine: every key (R, P, L, stop) in every state, listeners, disk errors."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from handteach.devices.null import NullDevice
from handteach.mapping.base import ArmCommand
from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, DemoStep, RecordedObservation
from handteach.teach.machine import Key, TeachMachine, TeachSnapshot, TeachState
from handteach.teach.playback import PlaybackOptions, Player


class CountingDevice(NullDevice):
    """A null arm that remembers every command and stop."""

    def __init__(self, profile) -> None:
        super().__init__(profile)
        self.moves: list[np.ndarray] = []
        self.grippers: list[float] = []
        self.stops = 0

    def move_to(self, q_rad, moving_time_s=2.0, blocking=True):
        self.moves.append(np.asarray(q_rad, dtype=float).copy())
        return super().move_to(q_rad, moving_time_s, blocking)

    def set_gripper(self, width_m, blocking=False):
        self.grippers.append(width_m)
        return super().set_gripper(width_m, blocking)

    def stop(self) -> None:
        self.stops += 1


class PermitClock:
    """Time passes only when the test hands out permits, so a playback can be held in a phase."""

    def __init__(self) -> None:
        self.permits = threading.Semaphore(0)
        self.t = 0.0
        self.waiting = threading.Event()     # a sleep is blocked waiting for a permit

    def now_s(self) -> float:
        return self.t

    def sleep(self, seconds: float, stop: threading.Event) -> bool:
        while not stop.is_set():
            self.waiting.set()
            if self.permits.acquire(timeout=0.005):
                self.waiting.clear()
                self.t += seconds
                return not stop.is_set()
        self.waiting.clear()
        return False

    def allow(self, n: int = 1) -> None:
        for _ in range(n):
            self.permits.release()


class FakeRecorder:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.steps: list[DemoStep] = []
        self.observations: list[RecordedObservation] = []
        self.closed = False

    def add_step(self, step: DemoStep) -> None:
        self.steps.append(step)

    def add_observation(self, record: RecordedObservation) -> None:
        self.observations.append(record)

    def close(self, wait: bool = True, timeout_s: float = 10.0) -> str | None:
        self.closed = True
        return None


@pytest.fixture
def px100():
    return load_profile("px100")


class Rig:
    """A machine with a counting null arm, a permit clock and fake recorders."""

    def __init__(self, profile, tmp_path: Path) -> None:
        self.profile = profile
        self.device = CountingDevice(profile)
        self.device.connect()
        self.clock = PermitClock()
        self.player = Player(self.device, PlaybackOptions(approach_time_s=3.0, step_time_s=0.6, timing="fixed"),
                             clock=self.clock)
        self.recorders: list[FakeRecorder] = []
        self.snapshots: list[TeachSnapshot] = []
        self.tmp_path = tmp_path
        self.machine = TeachMachine(self.make_info, self.make_recorder, self.player)
        self.machine.add_listener(self.snapshots.append)
        self.phase_changed = threading.Condition()

    def make_info(self) -> DemoInfo:
        return DemoInfo(self.profile.name, self.profile.arm_joints, "test", "2026-12-12T00:00:00+00:00")

    def make_recorder(self, info, on_error):
        recorder = FakeRecorder(self.tmp_path / f"rec-{len(self.recorders)}.mcap")
        recorder.on_error = on_error
        self.recorders.append(recorder)
        return recorder

    def command(self, q, closed: bool, t: float) -> None:
        self.machine.on_command(ArmCommand(np.asarray(q, dtype=float), closed, None, t))

    def record_demo(self, n: int = 4) -> None:
        assert self.machine.press("R").accepted
        for i in range(n):
            self.command([0.1 * i, 0.2, -0.1, 0.0], i >= n // 2, 10.0 + i / 30)
        assert self.machine.press("R").accepted

    def wait_until(self, predicate, timeout_s: float = 5.0) -> None:
        deadline = threading.Event()
        timer = threading.Timer(timeout_s, deadline.set)
        timer.start()
        try:
            while not predicate():
                if deadline.wait(0.002):
                    raise AssertionError(f"timed out; state {self.machine.snapshot()}")
        finally:
            timer.cancel()


@pytest.fixture
def rig(px100, tmp_path):
    r = Rig(px100, tmp_path)
    yield r
    r.machine.shutdown()
    r.machine.wait_playback(5.0)


# -- IDLE ---------------------------------------------------------------------------------------
def test_idle_without_a_recording(rig: Rig) -> None:
    m = rig.machine
    assert m.state is TeachState.IDLE
    result = m.press("P")
    assert not result.accepted and "nothing recorded" in result.reason
    assert m.snapshot().message == result.reason, "the reason is visible in the overlay/console"
    result = m.press("stop")
    assert not result.accepted and "nothing to stop" in result.reason
    assert m.press("L").accepted and m.loop
    assert m.press("L").accepted and not m.loop
    assert m.state is TeachState.IDLE and rig.device.moves == []
    assert not m.press("x").accepted


def test_r_starts_and_stops_a_recording_of_active_commands_only(rig: Rig) -> None:
    m = rig.machine
    rig.command([0.5, 0, 0, 0], False, 1.0)          # before R: not recorded
    result = m.press(Key.RECORD)
    assert result.accepted and m.state is TeachState.RECORDING
    for i in range(7):
        rig.command([0.1 * i, 0.2, -0.3, 0.0], i >= 4, 2.0 + i * 0.1)
    snap = m.snapshot()
    assert snap.state is TeachState.RECORDING and snap.steps_recorded == 7
    assert rig.snapshots[-1].steps_recorded in (5, 7), "listeners see the count grow"
    result = m.press("R")
    assert result.accepted and "recorded 7 steps" in result.reason
    assert m.state is TeachState.IDLE
    demo = m.selected
    assert demo is not None and len(demo.steps) == 7
    assert [s.gripper_closed for s in demo.steps] == [False] * 4 + [True] * 3
    assert demo.steps[0].t_s == 0.0 and demo.steps[-1].t_s == pytest.approx(0.6)
    rec = rig.recorders[0]
    assert rec.closed and len(rec.steps) == 7
    rig.command([0.9, 0, 0, 0], True, 9.0)          # after R: not recorded
    assert len(demo.steps) == 7 and m.snapshot().steps_recorded == 7
    assert rig.device.moves == [], "recording never commands the arm itself"


def test_keys_while_recording(rig: Rig) -> None:
    m = rig.machine
    m.press("R")
    rig.command([0.1, 0.2, 0.3, 0.0], False, 1.0)
    result = m.press("P")
    assert not result.accepted and "recording" in result.reason and m.state is TeachState.RECORDING
    assert m.press("L").accepted and m.loop and m.state is TeachState.RECORDING
    result = m.press("stop")
    assert result.accepted and m.state is TeachState.IDLE and m.selected is not None
    assert len(m.selected.steps) == 1


def test_an_empty_recording_is_discarded(rig: Rig) -> None:
    m = rig.machine
    m.press("R")
    result = m.press("R")
    assert result.accepted and "discarded" in result.reason
    assert m.selected is None and not m.press("P").accepted


def test_no_recording_file_keeps_the_machine_idle(px100, tmp_path) -> None:
    def failing(info, on_error):
        raise OSError(28, "No space left on device")

    m = TeachMachine(lambda: DemoInfo("px100", px100.arm_joints, "t", "now"), failing)
    result = m.press("R")
    assert not result.accepted and "No space left" in result.reason
    assert m.state is TeachState.IDLE


def test_a_writer_error_ends_the_recording_and_keeps_the_steps(rig: Rig) -> None:
    m = rig.machine
    m.press("R")
    for i in range(3):
        rig.command([0.1 * i, 0, 0, 0], False, float(i))
    rig.recorders[0].on_error("disk full while writing rec-0.mcap")   # from the writer thread
    assert m.state is TeachState.IDLE
    assert "disk full" in m.snapshot().message
    assert m.selected is not None and len(m.selected.steps) == 3
    rig.command([0.5, 0, 0, 0], False, 5.0)        # live control goes on; nothing recorded
    assert len(m.selected.steps) == 3


# -- PLAYING ------------------------------------------------------------------------------------
def test_p_plays_through_approach_and_steps_and_ends_idle(rig: Rig) -> None:
    rig.record_demo(4)
    m = rig.machine
    result = m.press("P")
    assert result.accepted
    snap = m.snapshot()
    assert snap.state is TeachState.PLAYING and snap.phase == "approach"
    rig.clock.allow(1)                               # the approach move's time passes
    rig.wait_until(lambda: m.snapshot().phase == "steps")
    rig.clock.allow(10)
    assert m.wait_playback(5.0)
    assert m.state is TeachState.IDLE and "done (1 cycle)" in m.snapshot().message
    demo = m.selected
    assert demo is not None
    sent = rig.device.moves
    assert len(sent) == len(demo.steps)              # approach to the first pose, then every step
    for q_sent, step in zip(sent, demo.steps, strict=True):
        np.testing.assert_allclose(q_sent, step.q_rad)
    # first gripper state with the approach (open), then closed at the step where it changed
    g = rig.profile.gripper
    assert rig.device.grippers == [g.open_width_m, g.closed_width_m]


def test_p_during_the_approach_stops_at_once_and_the_arm_holds(rig: Rig) -> None:
    rig.record_demo(4)
    m = rig.machine
    m.press("P")
    rig.wait_until(lambda: rig.clock.waiting.is_set())      # inside the approach move
    assert m.snapshot().phase == "approach"
    moves_before = len(rig.device.moves)
    stops_before = rig.device.stops
    result = m.press("P")
    assert result.accepted and "stopped" in result.reason
    assert m.state is TeachState.IDLE, "stopping does not wait for the player thread"
    assert rig.device.stops > stops_before, "the arm is told to hold where it is"
    assert m.wait_playback(5.0)
    rig.clock.allow(20)
    assert len(rig.device.moves) == moves_before, "no command after the stop"
    assert m.state is TeachState.IDLE


@pytest.mark.parametrize("stop_key", ["P", "stop"])
def test_stop_keys_during_the_steps(rig: Rig, stop_key: str) -> None:
    rig.record_demo(6)
    m = rig.machine
    m.press("P")
    rig.clock.allow(1)                               # the approach's time passes
    # approach and first step sent; the first step's time is blocked
    rig.wait_until(lambda: len(rig.device.moves) == 2 and rig.clock.waiting.is_set())
    assert m.snapshot().phase == "steps"
    moves = len(rig.device.moves)
    assert m.press(stop_key).accepted and m.state is TeachState.IDLE
    assert m.wait_playback(5.0)
    rig.clock.allow(20)
    assert len(rig.device.moves) == moves
    assert m.last_result is not None and m.last_result.stopped


def test_r_during_playback_is_ignored(rig: Rig) -> None:
    rig.record_demo(4)
    m = rig.machine
    m.press("P")
    result = m.press("R")
    assert not result.accepted and "stop the playback first" in result.reason
    assert m.state is TeachState.PLAYING
    rig.clock.allow(1)
    rig.wait_until(lambda: m.snapshot().phase == "steps")
    assert not m.press("R").accepted and m.state is TeachState.PLAYING
    assert len(rig.recorders) == 1, "no new recording was started"
    m.press("stop")


def test_l_during_playback_loops_and_unloops(rig: Rig) -> None:
    rig.record_demo(4)
    m = rig.machine
    m.press("P")
    rig.clock.allow(1)
    rig.wait_until(lambda: m.snapshot().phase == "steps")
    result = m.press("L")
    assert result.accepted and m.loop and "end of this cycle" in result.reason
    assert m.state is TeachState.PLAYING
    rig.clock.allow(3 + 1)                           # the 3 steps, then the loop-back approach
    rig.wait_until(lambda: m.snapshot().cycle >= 1)
    assert m.state is TeachState.PLAYING, "with loop on, playback goes on after the first cycle"
    assert m.press("L").accepted and not m.loop
    rig.clock.allow(40)
    assert m.wait_playback(5.0)
    assert m.state is TeachState.IDLE
    assert m.last_result is not None and m.last_result.cycles_done == 2


def test_l_in_the_approach_toggles_without_stopping(rig: Rig) -> None:
    rig.record_demo(4)
    m = rig.machine
    m.press("P")
    assert m.snapshot().phase == "approach"
    assert m.press("L").accepted and m.loop
    assert m.state is TeachState.PLAYING and m.snapshot().phase == "approach"
    m.press("P")
    assert m.wait_playback(5.0)


def test_playback_of_a_demonstration_for_another_arm_fails_with_a_reason(rig: Rig, px100) -> None:
    from handteach.teach.demonstration import Demonstration

    other = Demonstration(DemoInfo("panda", tuple(f"j{i}" for i in range(7)), "t", "now"),
                          [DemoStep(0.0, np.zeros(7), False)])
    rig.machine.select(other, "panda-demo")
    rig.machine.press("P")
    assert rig.machine.wait_playback(5.0)
    rig.wait_until(lambda: rig.machine.state is TeachState.IDLE)
    assert "recorded for panda" in rig.machine.snapshot().message
    assert rig.device.moves == []


def test_overlay_text_follows_the_state(rig: Rig) -> None:
    m = rig.machine
    assert m.snapshot().overlay_text() == "Idle | steps: 0 | loop: off"
    m.press("R")
    rig.command([0, 0, 0, 0], False, 0.0)
    assert m.snapshot().overlay_text() == "Recording | steps: 1 | loop: off"
    m.press("R")
    m.press("L")
    m.press("P")
    assert m.snapshot().overlay_text() == "Playing (approach) | steps: 1 | loop: on"
    m.press("P")


def test_observations_are_kept_beside_the_steps(rig: Rig) -> None:
    from handteach.hand.landmarks import NUM_LANDMARKS, HandObservation

    m = rig.machine
    good = HandObservation(np.full((NUM_LANDMARKS, 3), 100.0), np.zeros((NUM_LANDMARKS, 3)), "Right", 0.9, 5.0,
                           (640, 480), 3)
    bad = HandObservation(np.full((NUM_LANDMARKS, 3), np.nan), np.zeros((NUM_LANDMARKS, 3)), "Right", 0.9, 5.1,
                          (640, 480), 4)
    m.on_observation(good)                              # idle: not kept
    m.press("R")
    m.on_observation(good)
    m.on_observation(bad)                               # NaN landmarks: not kept
    rig.command([0, 0, 0, 0], False, 5.2)
    m.press("R")
    assert m.selected is not None
    assert len(m.selected.observations) == 1 and len(rig.recorders[0].observations) == 1
    assert m.selected.steps[0].t_s == pytest.approx(0.2), "steps are timed from the first frame seen"


def test_a_stop_before_the_playback_thread_runs_still_stops_it(px100, tmp_path) -> None:
    """P then Space in quick succession: the playback thread may start only after the stop."""
    pending: list = []
    rig = Rig(px100, tmp_path)
    rig.machine = TeachMachine(rig.make_info, rig.make_recorder, rig.player, spawn=pending.append)
    rig.record_demo()
    assert rig.machine.press("P").accepted
    assert rig.machine.press("stop").accepted
    assert rig.machine.state is TeachState.IDLE
    moves_before = len(rig.device.moves)
    worker = threading.Thread(target=pending.pop())
    worker.start()
    rig.clock.allow(1000)
    worker.join(5.0)
    assert not worker.is_alive(), "the late playback thread must end at once"
    assert len(rig.device.moves) == moves_before, "the arm got no command after the stop"
    assert not rig.player.playing
    assert rig.machine.press("P").accepted, "a new P works after the stop"
    rig.machine.press("stop")
    rig.machine.shutdown()


def test_p_may_play_another_demonstration_on_another_player_and_stop_stops_that_one(rig: Rig) -> None:
    """The window's adapted replay: the selection adapted, on a player in the scene as it stands now."""
    from handteach.teach.demonstration import Demonstration

    rig.record_demo(6)
    m = rig.machine
    selected = m.selected
    assert selected is not None
    adapted = Demonstration(selected.info, [DemoStep(s.t_s, s.q_rad + 0.05, s.gripper_closed) for s in selected.steps])
    other = Player(rig.device, PlaybackOptions(approach_time_s=3.0, restore_objects=False, preflight=False),
                   clock=rig.clock)
    result = m.play(adapted, other, note="adapted (moved)")
    assert result.accepted and "adapted (moved)" in result.reason
    assert other.playing and not rig.player.playing and m.played is adapted and m.selected is selected
    rig.clock.allow(1)
    rig.wait_until(lambda: len(rig.device.moves) >= 1)
    assert np.allclose(rig.device.moves[0], adapted.steps[0].q_rad)   # the approach heads for the adapted pose
    assert m.press("P").accepted and m.state is TeachState.IDLE       # P again stops the replay under way
    assert m.wait_playback(5.0) and not other.playing
    assert m.last_result is not None and m.last_result.stopped
