"""The operator's hand space: the demo hand's wrist follows the gripper through a known
similarity at the hand-space prompts, and the calibration's Cartesian fit finds it on both
arms; captures at one 3D place are refused whatever the picture shows."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.mapping.calibration import (
    CalibrationError,
    CalibrationPoint,
    check_new_point,
    hand_space_prompts,
)
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.tracking.demo_calibration import demo_hand_space_error, run_demo_calibration
from handteach.tracking.demo_hand import demo_hand_space, hand_space_place


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_the_demo_hands_hand_space_is_recovered(robot: str) -> None:
    error = demo_hand_space_error(load_profile(robot))
    assert error is not None, "the Cartesian fit was refused"
    assert error.position_mm < 5.0 and error.rotation_deg < 2.0 and abs(error.scale_pct) < 2.0


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_the_fitted_mapping_puts_a_new_hand_place_where_its_gripper_is(robot: str) -> None:
    """Poses that were never prompted (random, inside the joint limits near home): the wrist
    the demo hand shows for each maps onto that pose's gripper through the fitted transform."""
    profile = load_profile(robot)
    model = RobotModel(profile)
    _, result = run_demo_calibration(profile, hold_s=0.5)
    assert result.cartesian is not None
    fitted, truth = result.cartesian.transform, demo_hand_space(profile)
    rng = np.random.default_rng(11)
    span = 0.15 * (profile.upper_rad - profile.lower_rad)
    for _ in range(20):
        q = profile.clip(profile.home_rad + rng.uniform(-span, span))
        ee = model.frame_position(q)
        wrist_cam = truth.R_cam_to_base.T @ (ee - truth.t_base_m) / truth.scale
        assert np.linalg.norm(fitted.apply(wrist_cam) - ee) < 0.005
        center, prof = hand_space_place(q, profile)
        assert 0 < center[0] < 640 and 0 < center[1] < 480 and prof > 40


def test_a_second_capture_at_one_3d_place_is_refused() -> None:
    profile = load_profile("px100")
    first, second = hand_space_prompts(profile)[:2]
    here = CalibrationPoint(first, np.array([300.0, 200.0]), 90.0, (640, 480), np.array([0.0, 0.05, 0.5]))
    # far away in the picture's numbers, but the wrist is 1 cm from the first one's
    near = CalibrationPoint(second, np.array([400.0, 300.0]), 90.0, (640, 480), np.array([0.01, 0.05, 0.5]))
    with pytest.raises(CalibrationError, match="point 1"):
        check_new_point([here], near)
    away = CalibrationPoint(second, np.array([300.0, 200.0]), 90.0, (640, 480), np.array([0.08, 0.05, 0.5]))
    check_new_point([here], away)     # the same picture place, but 8 cm from the first wrist: a new place
