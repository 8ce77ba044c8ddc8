"""The window's simulated arm in a child process: the same arm as SimDevice's realtime one,
limits held for random targets, calls answered during a blocking move, and a lost child
reported as an error, not a hang."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from handteach.devices.base import DeviceError
from handteach.devices.sim_process import SimProcessDevice
from handteach.robot.profile import load_profile


@pytest.fixture(params=["px100", "panda"])
def arm(request):
    device = SimProcessDevice(load_profile(request.param))
    device.connect()
    yield device
    device.disconnect()


def test_random_targets_are_reached_within_the_limits(arm) -> None:
    """Fuzzed targets, a third of them beyond the limits: the arm arrives at the clipped target,
    and no joint is ever seen past a limit, during the moves or after."""
    profile = arm.profile
    rng = np.random.default_rng(11)
    span = profile.upper_rad - profile.lower_rad
    low, high = profile.lower_rad - 0.3 * span, profile.upper_rad + 0.3 * span
    seen: list[np.ndarray] = []
    stop_watching = threading.Event()

    def watch() -> None:
        while not stop_watching.is_set():
            seen.append(arm.state().q_rad)
            time.sleep(0.01)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        for _ in range(4):
            target = rng.uniform(low, high)
            report = arm.move_to(target, moving_time_s=0.8, blocking=False)
            assert report.sent
            arm.wait_for_motion(timeout_s=0.5)   # an arm blocked by the table never settles
            expected = np.clip(target, profile.lower_rad, profile.upper_rad)
            np.testing.assert_allclose(report.sent_rad, expected)
            assert bool(report.clipped_joints) == bool(np.any(expected != target))
            assert not arm.state().moving
    finally:
        stop_watching.set()
        watcher.join(2.0)
    seen_q = np.array(seen)
    assert len(seen_q) > 50, "the state is read while the arm moves"
    assert np.all(seen_q >= profile.lower_rad - 2e-3) and np.all(seen_q <= profile.upper_rad + 2e-3)


def test_a_reachable_target_is_reached(arm) -> None:
    home = arm.profile.home_rad
    assert arm.move_to(home, moving_time_s=1.0, blocking=True).sent
    assert np.max(np.abs(arm.state().q_rad - home)) < 2e-3
    assert not arm.state().moving


def test_bad_targets_are_refused_and_nothing_moves(arm) -> None:
    before = arm.state().q_rad
    nan_target = arm.profile.home_rad.copy()
    nan_target[0] = np.nan
    report = arm.move_to(nan_target, blocking=True)
    assert not report.sent and "non-finite" in report.refused_reason
    assert not arm.move_to(np.zeros(arm.profile.dof + 1), blocking=False).sent
    time.sleep(0.2)
    assert np.max(np.abs(arm.state().q_rad - before)) < 1e-3
    with pytest.raises(ValueError):
        arm.set_gripper(float("nan"))
    with pytest.raises(KeyError):
        arm.object_pose("no such object")


def test_stop_is_answered_during_a_blocking_move(arm) -> None:
    """A blocking move waits on this side: another thread's stop reaches the arm at once."""
    profile = arm.profile
    arm.move_to(profile.home_rad, 1.0, blocking=True)
    far = np.clip(profile.home_rad + 0.8, profile.lower_rad, profile.upper_rad)
    started = time.monotonic()
    threading.Timer(0.4, arm.stop).start()
    arm.move_to(far, moving_time_s=4.0, blocking=True)
    assert time.monotonic() - started < 2.5, "the blocking move ended with the stop, not at its planned end"
    q_stopped = arm.state().q_rad
    time.sleep(0.3)
    assert np.max(np.abs(arm.state().q_rad - q_stopped)) < 2e-3, "the stopped arm holds"
    assert np.max(np.abs(q_stopped - far)) > 0.1


def test_a_lost_simulator_is_an_error_not_a_hang() -> None:
    device = SimProcessDevice(load_profile("px100"))
    device.connect()
    assert device.state().connected
    process = device._process
    assert process is not None and process.is_alive()
    os.kill(process.pid, signal.SIGKILL)
    process.join(5.0)
    started = time.monotonic()
    with pytest.raises(DeviceError, match="simulation stopped"):
        device.move_to(device.profile.home_rad, blocking=False)
    assert time.monotonic() - started < 6.0
    state = device.state()
    assert not state.connected and "simulation stopped" in (state.error or "")
    with pytest.raises(DeviceError):
        device.stop() if device.connected else device.link_poses()
    device.disconnect()     # safe after a loss
    device.connect()        # and a new simulator starts
    assert device.state().connected
    device.disconnect()
    assert not device.connected


def test_a_playback_on_the_child_process_arm_is_not_rehearsed() -> None:
    """The simulated arm is no real arm, wherever it runs: a replay starts at once, without the
    rehearsal a real arm's first replay gets (the window's replays waited for it)."""
    from handteach.devices.sim import SimDevice
    from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
    from handteach.teach.playback import PlaybackOptions, Player, is_real_arm

    profile = load_profile("px100")
    device = SimProcessDevice(profile)
    assert not is_real_arm(device) and not is_real_arm(SimDevice(profile))
    device.connect()
    try:
        start = device.state().q_rad
        demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now"))
        for k in range(3):
            demo.append(DemoStep(0.2 * k, start + np.array([0.1 * (k + 1), 0.1, -0.1, 0.0]), False))
        kinds: list[str] = []
        result = Player(device, PlaybackOptions(approach_time_s=2.0, step_time_s=0.2)).play(
            demo, on_event=lambda event: kinds.append(event.kind))
        assert result.ok, result.failed
        assert "rehearsal" not in kinds and "done" in kinds
        assert np.max(np.abs(device.state().q_rad - demo.steps[-1].q_rad)) < 0.02
    finally:
        device.disconnect()


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_a_simulator_killed_mid_replay_is_a_lost_arm(robot: str) -> None:
    """The simulated arm powers off (its process SIGKILLed) during a replay: the replay ends at
    once as a lost arm, not as drift or a hang, and a new simulator connects."""
    from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
    from handteach.teach.playback import PlaybackEvent, PlaybackOptions, Player

    profile = load_profile(robot)
    device = SimProcessDevice(profile, scene="table")
    device.connect()
    try:
        rng = np.random.default_rng(7)
        start = device.state().q_rad
        demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now"))
        amplitude = rng.uniform(0.1, 0.3, profile.dof)
        for k in range(60):
            q = np.clip(start + amplitude * np.sin(0.15 * k), profile.lower_rad, profile.upper_rad)
            demo.append(DemoStep(0.1 * k, q, False))
        killed: list[float] = []
        ended: list[float] = []

        def on_event(event: PlaybackEvent) -> None:
            if event.kind == "step" and event.step == 10 and not killed:
                assert device._process is not None
                os.kill(device._process.pid, signal.SIGKILL)
                killed.append(time.monotonic())
            if event.kind == "failed":
                ended.append(time.monotonic())

        result = Player(device, PlaybackOptions(timing="recorded", preflight=False)).play(demo, on_event=on_event)
        assert killed and ended, result
        assert result.arm_lost and result.drift is None, result.failed
        assert result.failed is not None and "simulation stopped" in result.failed
        assert ended[0] - killed[0] < 1.0
        assert not device.state().connected
        device.disconnect()
        device.connect()         # the operator connects again: a new simulator
        assert device.state().connected
        assert device.move_to(profile.home_rad, 1.0, blocking=True).sent
    finally:
        device.disconnect()
