"""The drift watchdog tells a blocked arm (the plan moves on, the arm does not) from a controller
that does not follow (the arm moves by itself, or along the plan but not as planned): on random
windows of motion, and on the simulated PX100 with a post in its path or its servos' torque cut."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.devices.sim import SimConfig, SimDevice
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.drift import BLOCKED_PROGRESS, PLAN_STILL_RAD, SELF_MOTION_FACTOR, SELF_MOTION_RAD, judge_drift
from handteach.teach.playback import PlaybackOptions, Player

JOINTS = ("waist", "shoulder", "elbow", "wrist_angle")


@pytest.mark.parametrize("seed", range(30))
def test_random_windows_are_judged_by_what_the_arm_made_of_its_plan(seed):
    rng = np.random.default_rng(seed)
    j = int(rng.integers(4))
    planned = rng.normal(0, 0.1, 4)
    planned[j] = rng.choice([-1, 1]) * rng.uniform(0.03, 0.3)
    noise = rng.normal(0, 0.002, 4)
    # the furthest-off joint stands or is pushed back while its plan moves on: blocked
    moved = planned * rng.uniform(0.5, 1.0, 4) + noise
    moved[j] = planned[j] * rng.uniform(-0.8, BLOCKED_PROGRESS - 0.05)   # within what its plan asked
    held = judge_drift(JOINTS, j, 0.3, moved, planned)
    assert held.cause == "blocked" and held.progress < BLOCKED_PROGRESS and JOINTS[j] in held.detail
    # it goes along the plan, too fast: off the plan
    moved[j] = planned[j] * rng.uniform(1.5, 4.0)
    assert judge_drift(JOINTS, j, 0.3, moved, planned).cause == "off_plan"
    # the plan stood and the joint moved by itself (sagging under a load): off the plan, never blocked
    still = rng.uniform(-0.5, 0.5, 4) * PLAN_STILL_RAD
    sag = np.zeros(4)
    sag[j] = rng.choice([-1, 1]) * rng.uniform(0.05, 0.3)
    sagged = judge_drift(JOINTS, j, 0.3, sag, still)
    assert sagged.cause == "off_plan" and sagged.progress is None and "by itself" in sagged.detail
    # ... as when it moved several times what its plan asked, whichever way
    runaway = planned.copy()
    runaway[j] = rng.choice([-1, 1]) * rng.uniform(SELF_MOTION_FACTOR + 0.5, 10) * abs(planned[j])
    assert judge_drift(JOINTS, j, 0.3, runaway, planned).cause == "off_plan"
    # a joint that was not meant to move, nudged while the rest of the arm stood: blocked
    others = planned.copy()
    others[j] = 0.0
    nudged = 0.002 * rng.normal(0, 1, 4)
    nudged[j] = rng.choice([-1, 1]) * rng.uniform(0.0, 0.9 * SELF_MOTION_RAD)
    if float(np.max(np.abs(others))) >= PLAN_STILL_RAD:
        judged = judge_drift(JOINTS, j, 0.3, nudged, others)
        expected = float(np.dot(nudged, others) / np.dot(others, others))
        assert judged.progress == pytest.approx(expected)
        assert judged.cause == ("blocked" if expected < BLOCKED_PROGRESS else "off_plan")


def _sweep(profile, rng) -> Demonstration:
    arm = [rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), 0.0]
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now"))
    for k in range(9):
        demo.append(DemoStep(0.5 * k, np.array([-0.9 + 1.8 * k / 8, *arm]), False))
    return demo


@pytest.mark.parametrize("seed", range(2))
def test_a_post_in_the_path_is_blocked_and_a_weak_servo_is_off_the_plan(seed):
    profile = load_profile("px100")
    rng = np.random.default_rng(100 + seed)
    demo = _sweep(profile, rng)
    options = PlaybackOptions(drift_joint_rad=float(rng.uniform(0.1, 0.2)), drift_ee_m=float(rng.uniform(0.02, 0.04)))

    # a post the recording never saw, standing in the sweep
    blocked_arm = SimDevice(profile, scene="table")
    blocked_arm.connect()
    try:
        reach = float(np.hypot(*RobotModel(profile).frame_position(demo.steps[0].q_rad * [0, 1, 1, 1])[:2]))
        post_waist = float(rng.uniform(-0.2, 0.4))
        c = blocked_arm.client
        shape = c.createCollisionShape(c.GEOM_BOX, halfExtents=[0.015, 0.015, 0.12])
        c.createMultiBody(0, shape, -1, [0.7 * reach * np.cos(post_waist), 0.7 * reach * np.sin(post_waist), 0.12])
        result = Player(blocked_arm, options).play(demo)
        assert result.drift is not None and result.drift.cause == "blocked", result.failed
        assert "blocked" in result.drift.reason and "of its planned motion" in result.drift.reason
        assert blocked_arm.state().q_rad[0] < post_waist      # it never passed the post
    finally:
        blocked_arm.disconnect()

    # servos whose torque is cut below what holds the arm up: it sags while the plan stands
    weak_arm = SimDevice(profile, scene="table",
                         config=SimConfig(arm_torque_nm=float(rng.uniform(0.03, 0.06)), torque_headroom=0.0))
    weak_arm.connect()
    try:
        result = Player(weak_arm, options).play(demo)
        drift = result.drift
        assert drift is not None and drift.cause == "off_plan", result.failed
        assert "does not follow" in drift.reason and "by itself" in drift.reason
        # stopped as soon as it crossed a threshold (within one watch interval's motion)
        over = max(drift.joint_drift_rad - options.drift_joint_rad, drift.ee_drift_m - options.drift_ee_m)
        assert 0 < over < 0.05
    finally:
        weak_arm.disconnect()

    # servos that saturate mid-move (enough torque to hold, not to track): they do not follow either
    saturated_arm = SimDevice(profile, scene="table",
                              config=SimConfig(arm_torque_nm=float(rng.uniform(0.18, 0.22)), torque_headroom=0.0))
    saturated_arm.connect()
    try:
        result = Player(saturated_arm, options).play(demo)
        assert result.drift is not None and result.drift.cause == "off_plan", result.failed
    finally:
        saturated_arm.disconnect()
