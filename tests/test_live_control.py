"""The live control step: no command without a hand, hold on loss, rate-limited steps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handteach.devices.null import NullDevice
from handteach.devices.sim import SimDevice
from handteach.hand.landmarks import HandObservation, Landmark
from handteach.mapping.seed_b import SeedBMapping
from handteach.robot.profile import load_profile
from handteach.teach.live import LiveControlConfig, LiveController
from handteach.tracking.demo_hand import DemoHand, DemoKeyframe

FPS = 30.0


@pytest.fixture(scope="module")
def profile():
    return load_profile("px100")


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class RecordingDevice(NullDevice):
    """A null arm that remembers what it was told."""

    def __init__(self, profile) -> None:
        super().__init__(profile)
        self.moves: list[np.ndarray] = []
        self.gripper: list[float] = []
        self.stops = 0

    def move_to(self, q_rad, moving_time_s=2.0, blocking=True):
        assert not blocking and moving_time_s == pytest.approx(0.3)
        report = super().move_to(q_rad, moving_time_s, blocking)
        if report.sent:
            self.moves.append(report.sent_rad)
        return report

    def set_gripper(self, width_m, blocking=False):
        self.gripper.append(width_m)
        return super().set_gripper(width_m, blocking)

    def stop(self) -> None:
        self.stops += 1


def script_hand(center=(320.0, 200.0), prof=110.0, pinch=False, active=True) -> HandObservation:
    demo = DemoHand([DemoKeyframe(center, prof, pinch, active, hold_s=1.0)])
    obs = demo.observation_at(0.5, 0.0, 0)
    assert obs is not None
    return obs


def at(obs: HandObservation, t: float, index: int = 0) -> HandObservation:
    return dataclasses.replace(obs, capture_time_s=t, frame_index=index)


def make(profile, device=None, clock=None, **config):
    device = device or RecordingDevice(profile)
    device.connect()
    clock = clock or FakeClock()
    controller = LiveController(device, SeedBMapping(profile=profile), LiveControlConfig(**config), clock=clock)
    return controller, device, clock


def test_no_command_without_hand_activation_pose_or_valid_landmarks(profile):
    controller, device, clock = make(profile)
    nan = script_hand()
    nan.image_px[Landmark.THUMB_TIP, 1] = np.nan
    outside = dataclasses.replace(script_hand(), image_px=script_hand().image_px + [900.0, 0.0, 0.0])
    frames = [None, script_hand(active=False), nan, outside]
    statuses = []
    for i, obs in enumerate(frames):
        clock.t += 1 / FPS
        statuses.append(controller.step(None if obs is None else at(obs, clock.t, i)).status)
    assert statuses == ["lost", "inactive", "invalid", "invalid"]
    assert device.moves == [] and device.gripper == []
    clock.t += 1 / FPS
    assert controller.step(at(script_hand(), clock.t)).status == "sent"
    assert len(device.moves) == 1


def test_every_command_within_joint_limits_and_rate_limit(profile):
    controller, device, clock = make(profile)
    rng = np.random.default_rng(1)
    for i in range(60):
        clock.t += 1 / FPS
        center = (rng.uniform(60, 580), rng.uniform(160, 380))     # the whole hand inside the image
        controller.step(at(script_hand(center=center, prof=rng.uniform(40, 150)), clock.t, i))
    moves = np.array(device.moves)
    assert len(moves) == 60
    assert all(profile.within_limits(q) for q in moves)
    max_step = profile.velocity_rad_s / FPS
    assert np.all(np.abs(np.diff(moves, axis=0)) <= max_step + 1e-9)


def test_resume_after_a_hold_starts_from_the_arm_without_a_jump(profile):
    controller, device, clock = make(profile)
    q_arm = device.state().q_rad.copy()       # the null arm sits at the sleep pose
    clock.t += 1 / FPS
    first = controller.step(at(script_hand(center=(600.0, 400.0), prof=170.0), clock.t))
    assert first.status == "sent"
    step = np.abs(first.command.q_rad - q_arm)
    assert np.all(step <= profile.velocity_rad_s / FPS + 1e-9)
    assert np.any(step > 0.05)       # it did move, towards a pose far away
    assert np.linalg.norm(first.command.mapped_rad - first.command.q_rad) > 0.5


def test_one_frame_outlier_moves_the_arm_no_further_than_the_rate_limit(profile):
    controller, device, clock = make(profile)
    steady = script_hand(center=(320.0, 240.0))
    for i in range(40):
        clock.t += 1 / FPS
        controller.step(at(steady, clock.t, i))
    q_before = device.moves[-1].copy()
    clock.t += 1 / FPS
    outlier = script_hand(center=(80.0, 400.0), prof=150.0)     # one frame on the far side of the image
    out = controller.step(at(outlier, clock.t, 40))
    assert out.status == "sent"
    assert np.all(np.abs(device.moves[-1] - q_before) <= profile.velocity_rad_s / FPS + 1e-9)
    for i in range(41, 80):
        clock.t += 1 / FPS
        controller.step(at(steady, clock.t, i))
    assert device.moves[-1] == pytest.approx(q_before, abs=0.02)    # and it comes back


def test_hand_lost_mid_motion_holds_the_simulated_arm_within_100_ms(profile):
    sim = SimDevice(profile)          # fast clock: time moves with advance()
    sim.connect()
    try:
        clock = lambda: sim.sim_time_s  # noqa: E731
        controller = LiveController(sim, SeedBMapping(profile=profile), clock=clock)
        demo = DemoHand([DemoKeyframe((250.0, 150.0), 100.0, hold_s=0.2),
                         DemoKeyframe((420.0, 300.0), 140.0, move_s=1.5, hold_s=1.0)])
        for i in range(30):                      # the arm is moving fast when the hand vanishes
            obs = demo.observation_at(i / FPS, sim.sim_time_s, i)
            controller.step(obs)
            sim.advance(1 / FPS)
        assert np.max(np.abs(sim.state().dq_rad_s)) > 0.3
        sent = controller.stats.commands
        assert controller.step(None).status == "lost"
        sim.advance(0.1)
        assert np.max(np.abs(sim.state().dq_rad_s)) < 0.02      # at rest within 100 ms
        q_hold = sim.state().q_rad
        for _ in range(10):                      # no hand for a while: no command, the arm stays
            controller.step(None)
            sim.advance(1 / FPS)
        assert controller.stats.commands == sent
        assert sim.state().q_rad == pytest.approx(q_hold, abs=2e-3)
    finally:
        sim.disconnect()


def test_watchdog_holds_when_frames_stop_coming(profile):
    controller, device, clock = make(profile)
    for i in range(5):
        clock.t += 1 / FPS
        controller.step(at(script_hand(), clock.t, i))
    clock.t += 0.05
    assert not controller.watchdog() and device.stops == 0
    clock.t += 0.05                              # 100 ms without a frame
    assert controller.watchdog() and device.stops == 1
    assert not controller.commanding


def test_gripper_follows_the_pinch_once_per_change(profile):
    controller, device, clock = make(profile)
    pattern = [False] * 5 + [True] * 10 + [False] * 10
    for i, pinch in enumerate(pattern):
        clock.t += 1 / FPS
        controller.step(at(script_hand(pinch=pinch), clock.t, i))
    g = profile.gripper
    assert device.gripper == [g.open_width_m, g.closed_width_m, g.open_width_m]


def test_observers_get_every_command_with_its_latency(profile):
    controller, device, clock = make(profile)
    events = []
    controller.add_observer(events.append)
    controller.add_observer(lambda e: 1 / 0)      # a broken observer does not stop control
    for i in range(10):
        clock.t += 1 / FPS
        obs = at(script_hand(), clock.t - 0.012, i)     # captured 12 ms before the step
        controller.step(obs)
    assert len(events) == controller.stats.commands == 10
    assert [e.frame_index for e in events] == list(range(10))
    assert all(e.latency_s == pytest.approx(0.012) for e in events)
    assert controller.stats.latency_ms()["p50"] == pytest.approx(12.0)
    assert controller.stats.observer_errors == 10
    assert np.array_equal(events[-1].q_rad, device.moves[-1])


class WidthMapping:
    """A mapping with a continuous gripper width (as the Panda's retargeting has)."""

    name = "cartesian"

    def __init__(self, widths_m: list[float]) -> None:
        self.widths_m = list(widths_m)

    def reset(self, q_current_rad) -> None:
        pass

    def map(self, observation, q_current_rad, features=None):
        from handteach.mapping.base import ArmCommand

        width = self.widths_m.pop(0)
        return ArmCommand(np.asarray(q_current_rad, dtype=float), width < 0.02, width, observation.capture_time_s)


def test_a_continuous_gripper_width_is_streamed_beyond_a_deadband():
    panda = load_profile("panda")
    device = RecordingDevice(panda)
    device.connect()
    widths = [0.08, 0.0795, 0.07, 0.05, 0.0505, 0.01]
    clock = FakeClock()
    controller = LiveController(device, WidthMapping(widths), clock=clock)
    for _ in widths:
        clock.t += 1 / FPS
        obs = dataclasses.replace(script_hand(), capture_time_s=clock.t, image_size=(640, 480))
        assert controller.step(obs).status == "sent"
    # changes under the 2 mm deadband (0.5 mm) are not re-sent; the others are, in order
    assert device.gripper == [0.08, 0.07, 0.05, 0.01]


def test_disarm_keeps_the_arm_still_until_the_pose_is_taken_again(profile):
    controller, device, clock = make(profile)
    active, fist = script_hand(active=True), script_hand(active=False)
    t = clock.t
    for i in range(5):
        clock.t = t + i / FPS
        assert controller.step(at(active, clock.t, i)).status == "sent"
    controller.disarm()
    moves_at_stop, stops_at_stop = len(device.moves), device.stops
    assert stops_at_stop >= 1, "disarm holds the arm at once"
    for i in range(5, 15):                      # the hand keeps the pose: nothing moves
        clock.t = t + i / FPS
        assert controller.step(at(active, clock.t, i)).status == "disarmed"
    assert len(device.moves) == moves_at_stop and not controller.armed
    for i in range(15, 25):                     # a fist (the filter needs a few frames to see it)
        clock.t += 1 / FPS
        assert controller.step(at(fist, clock.t, i)).status in ("disarmed", "inactive")
    assert controller.armed and len(device.moves) == moves_at_stop
    for i in range(25, 35):                     # the pose again: control resumes
        clock.t += 1 / FPS
        controller.step(at(active, clock.t, i))
    assert len(device.moves) > moves_at_stop


def test_a_lost_frame_after_disarm_does_not_re_arm(profile):
    controller, device, clock = make(profile)
    active = script_hand(active=True)
    for i in range(3):
        clock.t += 1 / FPS
        controller.step(at(active, clock.t, i))
    controller.disarm()
    moves = len(device.moves)
    clock.t += 1 / FPS
    assert controller.step(None).status == "lost"            # the tracker missed one frame
    for i in range(3, 10):
        clock.t += 1 / FPS
        assert controller.step(at(active, clock.t, i)).status == "disarmed"
    assert len(device.moves) == moves
