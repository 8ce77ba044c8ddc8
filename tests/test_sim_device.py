"""The simulated arm: time profile, replacement, stop, limits, gripper and a held cube."""

from __future__ import annotations

import time

import numpy as np
import pytest

from handteach.devices import make_device
from handteach.devices.base import DeviceError
from handteach.devices.sim import SimConfig, SimDevice
from handteach.robot.ik import solve_ik
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile


@pytest.fixture
def px100():
    return load_profile("px100")


@pytest.fixture
def sim(px100):
    device = SimDevice(px100, scene="table")
    device.connect()
    yield device
    device.disconnect()


def _arrival_time(device: SimDevice, target: np.ndarray, horizon_s: float, tol: float = 1e-3) -> float:
    """Sim time at which every joint is within tol of target and stays there."""
    arrived_at = None
    worst_outside = 0.0
    profile = device.profile
    steps = int(horizon_s / device.config.timestep_s)
    for _ in range(steps):
        device.advance(device.config.timestep_s)
        q = device.state().q_rad
        worst_outside = max(worst_outside, float(np.max(q - profile.upper_rad)), float(np.max(profile.lower_rad - q)))
        inside = np.max(np.abs(q - target)) <= tol
        if inside and arrived_at is None:
            arrived_at = device.sim_time_s
        elif not inside:
            arrived_at = None
    assert worst_outside <= 1e-3, f"left the joint limits by {worst_outside} rad"
    assert arrived_at is not None, "never arrived"
    return arrived_at


@pytest.mark.parametrize("moving_time_s", [1.0, 2.0, 3.5])
def test_move_to_arrives_at_moving_time(sim: SimDevice, moving_time_s: float) -> None:
    sim.move_to(sim.profile.home_rad, 3.0)
    # the waist travels 1.2 rad: within 1e-3 rad only in the last 5 % of a quintic move
    target = np.array([1.2, 0.4, -0.6, 0.5])
    start = sim.sim_time_s
    report = sim.move_to(target, moving_time_s, blocking=False)
    assert report.sent and not report.clipped
    assert report.moving_time_s == moving_time_s, "this move is within the velocity limits"
    assert sim.sim_time_s == start, "non-blocking move_to must return before any motion"
    arrived = _arrival_time(sim, target, moving_time_s + 1.0) - start
    assert abs(arrived - moving_time_s) <= 0.05 * moving_time_s


def test_blocking_move_returns_at_the_target(sim: SimDevice) -> None:
    target = np.array([-0.8, 0.2, 0.3, -0.4])
    sim.move_to(target, 1.5, blocking=True)
    assert np.max(np.abs(sim.state().q_rad - target)) <= 1e-3
    assert 1.5 <= sim.sim_time_s <= 1.5 * 1.05 + 0.1


def test_move_to_the_joint_limits_never_overshoots(px100) -> None:
    # in free space: at its limits the PX100 would reach into the table
    sim = SimDevice(px100, scene="table", config=SimConfig(with_ground=False))
    sim.connect()
    for target in (px100.upper_rad, px100.lower_rad):
        report = sim.move_to(target, 1.0, blocking=False)
        _arrival_time(sim, target, report.moving_time_s + 1.0, tol=2e-3)
    sim.disconnect()


def test_new_target_replaces_the_old_smoothly(sim: SimDevice) -> None:
    first = np.array([1.5, 0.5, -0.5, 0.5])
    second = np.array([-0.5, -0.3, 0.4, -0.2])
    sim.move_to(first, 2.0, blocking=False)
    sim.advance(0.7)
    mid = sim.state()
    assert 0.1 < np.linalg.norm(mid.q_rad - first) < np.linalg.norm(first - np.array([0, -1.88, 1.5, 0.8]))
    sim.move_to(second, 1.0, blocking=False)
    peak_speed = 0.0
    for _ in range(int(1.5 / sim.config.timestep_s)):
        sim.advance(sim.config.timestep_s)
        peak_speed = max(peak_speed, float(np.max(np.abs(sim.state().dq_rad_s))))
    assert np.max(np.abs(sim.state().q_rad - second)) <= 1e-3
    assert peak_speed <= np.pi * 1.05, "the replacement must respect the velocity limit"


def test_stop_halts_within_50_ms(sim: SimDevice) -> None:
    sim.move_to(np.array([2.5, 0.5, -0.5, 0.5]), 1.5, blocking=False)
    sim.advance(0.6)
    speed_before = float(np.max(np.abs(sim.state().dq_rad_s)))
    assert speed_before > 2.0, "the arm should be moving fast before the stop"
    sim.stop()
    sim.advance(0.05)
    held = sim.state()
    # at rest 50 ms later: under 5 % of the speed it had, then no further travel
    assert np.max(np.abs(held.dq_rad_s)) < 0.05 * speed_before
    sim.advance(0.5)
    assert np.max(np.abs(sim.state().q_rad - held.q_rad)) < 3e-3
    assert not sim.state().moving


def test_out_of_limit_targets_are_clipped_and_reported(sim: SimDevice, px100) -> None:
    report = sim.move_to(np.array([4.0, -3.0, 0.0, 0.0]), 2.0)
    assert report.clipped_joints == ("waist", "shoulder")
    assert "waist" in report.message()
    np.testing.assert_allclose(report.sent_rad, [np.pi, px100.lower_rad[1], 0.0, 0.0])
    q = sim.state().q_rad
    assert px100.within_limits(q, tol=1e-3)


@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0], [0, np.inf, 0, 0], [0, 0, 0]])
def test_nan_and_malformed_targets_are_refused(sim: SimDevice, bad) -> None:
    before = sim.state().q_rad
    report = sim.move_to(np.array(bad, dtype=float), 1.0)
    assert not report.sent and report.refused_reason
    sim.advance(0.5)
    np.testing.assert_allclose(sim.state().q_rad, before, atol=1e-3)


def test_velocity_limit_stretches_a_too_fast_move(sim: SimDevice) -> None:
    report = sim.move_to(np.array([3.0, 0.0, 0.0, 0.0]), 0.2, blocking=False)
    assert report.moving_time_s > 0.2 and "slowed" in report.message()
    peak = 0.0
    while sim.state().moving:
        sim.advance(0.01)
        peak = max(peak, float(np.max(np.abs(sim.state().dq_rad_s))))
    assert peak <= np.pi * 1.02


def test_gripper_holds_the_cube_lifted_10_cm_for_5_s(px100) -> None:
    model = RobotModel(px100)
    with SimDevice(px100, scene="seed_b") as sim:
        cube = sim.scene.get("cube")
        cube_at = np.array(cube.position_m)
        yaw = cube.yaw_rad
        approach = cube_at - 0.06 * np.array([np.cos(yaw), np.sin(yaw), 0.0]) + [0, 0, 0.03]
        q_pre, _ = solve_ik(model, approach, px100.home_rad, pitch_rad=0.4)
        q_grasp, err = solve_ik(model, cube_at, q_pre, pitch_rad=0.4)
        assert err < 1e-4
        sim.open_gripper(blocking=True)
        sim.move_to(q_pre, 2.0)
        sim.move_to(q_grasp, 1.0)
        sim.close_gripper(blocking=True)
        assert sim.finger_contacts("cube") == 2
        assert abs(sim.state().gripper_width_m - 0.04) < 2e-3, "fingers stop on the 4 cm cube"
        q_lift, err = solve_ik(model, cube_at + [0, 0, 0.10], q_grasp, pitch_rad=0.0)
        assert err < 1e-4
        sim.move_to(q_lift, 1.5)
        lifted, _ = sim.object_pose("cube")
        assert lifted[2] - cube_at[2] >= 0.095
        tcp = model.frame_position(sim.state().q_rad)
        sim.advance(5.0)
        held, _ = sim.object_pose("cube")
        slip_m = np.linalg.norm((held - model.frame_position(sim.state().q_rad)) - (lifted - tcp))
        assert slip_m <= 0.002


def test_realtime_clock_follows_the_wall_clock(px100) -> None:
    with SimDevice(px100, scene="table", realtime=True) as sim:
        t0_wall, t0_sim = time.monotonic(), sim.sim_time_s
        report = sim.move_to(px100.home_rad, 1.0, blocking=True)
        assert report.sent
        elapsed_wall = time.monotonic() - t0_wall
        assert np.max(np.abs(sim.state().q_rad - px100.home_rad)) <= 1e-3
        assert sim.sim_time_s - t0_sim >= 1.0
        assert elapsed_wall >= 0.9, "a realtime arm cannot arrive before its moving time"
        with pytest.raises(DeviceError):
            sim.advance(0.1)


def test_null_device_checks_like_any_other(px100) -> None:
    device = make_device("null", px100)
    with pytest.raises(DeviceError):
        device.move_to(px100.home_rad)
    device.connect()
    report = device.move_to(np.array([0, 5.0, 0, 0]))
    assert report.clipped_joints == ("shoulder",)
    assert px100.within_limits(device.state().q_rad)
    assert not device.move_to(np.array([np.nan, 0, 0, 0])).sent
    with pytest.raises(ValueError, match="unknown device"):
        make_device("warp-drive", px100)


def test_a_target_replaced_in_motion_keeps_velocity_and_acceleration_limits(sim: SimDevice, px100) -> None:
    """The live loop replaces the target every frame: a reversal at speed must not exceed the limits."""
    sim.move_to(np.array([0.0, 0.0, 0.0, 0.0]), 2.0)
    sim.move_to(np.array([2.5, 0.0, 0.0, 0.0]), 1.2, blocking=False)
    sim.advance(0.6)                                    # the waist is near its peak speed
    assert abs(sim.state().dq_rad_s[0]) > 2.0
    report = sim.move_to(np.array([0.3, 0.0, 0.0, 0.0]), 0.3, blocking=False)   # behind it, too soon
    assert report.moving_time_s > 0.3 and "slowed" in report.message()
    segment = sim._segment
    assert segment is not None
    v_peak, a_peak = segment.peaks(201)
    assert np.all(v_peak <= px100.velocity_rad_s * (1 + 1e-3))
    assert np.all(a_peak <= px100.acceleration_rad_s2 * (1 + 1e-3))
    peak_speed = 0.0
    while sim.state().moving:
        sim.advance(0.01)
        peak_speed = max(peak_speed, float(np.max(np.abs(sim.state().dq_rad_s))))
    assert peak_speed <= np.pi * 1.05
    assert abs(sim.state().q_rad[0] - 0.3) < 2e-3


def test_a_dead_physics_thread_refuses_commands(px100, monkeypatch) -> None:
    with SimDevice(px100, scene="table", realtime=True) as sim:
        def broken_step() -> None:
            raise RuntimeError("physics server lost")

        monkeypatch.setattr(sim, "_step_once", broken_step)
        deadline = time.monotonic() + 2.0
        while sim.state().error is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert "physics server lost" in (sim.state().error or "")
        with pytest.raises(DeviceError, match="physics server lost"):
            sim.move_to(px100.home_rad, 1.0, blocking=False)
        with pytest.raises(DeviceError):
            sim.set_gripper(0.05)


def test_a_long_move_right_after_a_stop_does_not_swing_past(sim: SimDevice, px100) -> None:
    """STOP, then at once a slow move back (playback's approach while the arm still moves):
    the arm brakes and goes back, instead of carrying its speed on for a second."""
    sim.move_to(px100.home_rad, 2.0)
    sim.move_to(np.array([2.0, 0.0, 0.0, 0.0]), 1.0, blocking=False)
    sim.advance(0.4)
    speed = sim.state().dq_rad_s[0]
    assert speed > 1.5
    sim.stop()
    stopped_at = sim.state().q_rad[0]
    report = sim.move_to(np.array([0.2, 0.0, 0.0, 0.0]), 3.0, blocking=False)
    assert report.sent
    highest = stopped_at
    while sim.state().moving:
        sim.advance(0.01)
        highest = max(highest, float(sim.state().q_rad[0]))
    # a smooth (quintic) brake within the acceleration limit a carries it on by about 0.95 v²/a
    assert highest - stopped_at < 0.95 * speed**2 / px100.acceleration_rad_s2[0] + 0.05
    assert abs(sim.state().q_rad[0] - 0.2) < 2e-3
    assert report.moving_time_s < 3.0 + 1.0


def test_streamed_targets_still_blend_without_braking(sim: SimDevice, px100) -> None:
    """The live loop sends a target ahead of the moving arm every frame: no brake in between."""
    sim.move_to(px100.home_rad, 2.0)
    q = px100.home_rad.copy()
    speeds = []
    for _ in range(45):                      # 1.5 s of a hand moving the waist at 1 rad/s
        q[0] += 1.0 / 30.0
        sim.move_to(q, 0.3, blocking=False)
        sim.advance(1.0 / 30.0)
        speeds.append(sim.state().dq_rad_s[0])
    assert min(speeds[15:]) > 0.8, "the waist keeps following at the hand's speed"
