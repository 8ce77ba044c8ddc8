"""Calibration fits: the Seed-B ranges and the camera → workspace transform are recovered
from prompted points; degenerate captures are refused with a message that says what to do."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.hand.features import HandFeatures
from handteach.mapping.calibration import (
    CalibrationError,
    CalibrationPoint,
    CalibrationProfile,
    SteadyCapture,
    check_new_point,
    default_prompts,
    fit_calibration,
    fit_seed_b,
    load_profile_named,
    save_profile,
)
from handteach.mapping.seed_b import SeedBConfig, SeedBMapping
from handteach.mapping.workspace import WorkspaceTransform
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile

# an operator whose reach is not the paper's
KNOWN = SeedBConfig(center_x_px=(100.0, 540.0), waist_rad=(1.6, -1.6), prof_px=(70.0, 150.0),
                    shoulder_rad=(-1.2, 1.2), center_y_px=(60.0, 420.0), elbow_rad=(1.2, -1.5))


def _points(profile, config=KNOWN, noise_px=0.0, rng=None, transform=None):
    mapping = SeedBMapping(config)
    model = RobotModel(profile)
    points = []
    for prompt in default_prompts(profile):
        center, prof = mapping.features_for_joints(prompt.q_rad)
        if rng is not None:
            center = center + rng.normal(0, noise_px, 2)
            prof = prof + rng.normal(0, noise_px / 2)
        ee = model.frame_position(prompt.q_rad)
        wrist = None
        if transform is not None:
            # the wrist seen by the camera where the transform says it is
            wrist = transform.R_cam_to_base.T @ ((ee - transform.t_base_m) / transform.scale)
        points.append(CalibrationPoint(prompt, np.asarray(center), float(prof), (640, 480), wrist, ee))
    return points


def _features(x, y, prof):
    return HandFeatures(np.array([x, y]), prof, 100.0, 1.0, True, (640, 480), 0.0)


def test_fit_recovers_the_known_seed_b_mapping() -> None:
    profile = load_profile("px100")
    fit = fit_seed_b(_points(profile, rng=np.random.default_rng(1), noise_px=1.0), profile)
    known, fitted = SeedBMapping(KNOWN, profile), SeedBMapping(fit.config, profile)
    for x, y, prof in [(200, 150, 90), (320, 240, 110), (450, 330, 135), (150, 380, 80)]:
        q_known = known.joints_for_features(_features(x, y, prof))
        q_fit = fitted.joints_for_features(_features(x, y, prof))
        assert np.max(np.abs(q_known[:3] - q_fit[:3])) < 0.05
    assert fit.rms_rad < 0.05
    assert fit.residuals_rad.shape == (7, 3)


def test_cartesian_transform_is_recovered() -> None:
    profile = load_profile("px100")
    c, s = np.cos(0.3), np.sin(0.3)
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]) @ np.array(
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    truth = WorkspaceTransform(R, np.array([0.1, -0.05, 0.2]), 0.6)
    result = fit_calibration(_points(profile, transform=truth), profile)
    assert result.cartesian is not None
    assert np.allclose(result.cartesian.transform.R_cam_to_base, R, atol=1e-6)
    assert abs(result.cartesian.transform.scale - 0.6) < 1e-6
    assert result.cartesian.rms_m < 1e-6


def test_degenerate_captures_are_refused_with_advice() -> None:
    profile = load_profile("px100")
    points = _points(profile)
    with pytest.raises(CalibrationError, match="6 are needed"):
        fit_seed_b(points[:4], profile)
    # the hand never moved near/far: prof is the same everywhere
    flat = [CalibrationPoint(p.prompt, p.center_px, 100.0, p.image_size) for p in points]
    with pytest.raises(CalibrationError, match="nearer and farther"):
        fit_seed_b(flat, profile)
    # all points on one line in the image and depth
    line = [CalibrationPoint(p.prompt, np.array([100.0 + 50 * i, 80.0 + 40 * i]), 70.0 + 10 * i, p.image_size)
            for i, p in enumerate(points)]
    with pytest.raises(CalibrationError, match="one line"):
        fit_seed_b(line, profile)
    # the operator swapped two points: a large residual, the worst point named
    swapped = list(points)
    swapped[1], swapped[2] = (CalibrationPoint(points[1].prompt, points[2].center_px, points[2].prof_px, (640, 480)),
                              CalibrationPoint(points[2].prompt, points[1].center_px, points[1].prof_px, (640, 480)))
    with pytest.raises(CalibrationError, match="capture point"):
        fit_seed_b(swapped, profile)
    # a capture where an earlier one was
    with pytest.raises(CalibrationError, match="point 1"):
        check_new_point(points[:1], CalibrationPoint(points[1].prompt, points[0].center_px + 3, points[0].prof_px,
                                                     (640, 480)))


def test_steady_capture_waits_for_a_still_hand() -> None:
    steady = SteadyCapture(hold_s=1.0, tolerance_px=10.0)
    status, left, captured = steady.update(None, 0.0)
    assert captured is None and "no hand" in status
    for i in range(10):
        status, left, captured = steady.update(_features(300 + (40 if i == 5 else 0), 200, 100), i * 0.1)
        assert captured is None     # the move at i = 5 restarted the countdown
    t = 1.0
    while captured is None:
        status, left, captured = steady.update(_features(340, 200, 100), t)
        t += 0.1
        assert t < 3.0
    assert np.allclose(captured[0], [340, 200, 100])


def test_profile_round_trip(tmp_path) -> None:
    profile = load_profile("px100")
    points = _points(profile)
    result = fit_calibration(points, profile)
    saved = CalibrationProfile.from_result("bench A", "px100", "webcam:0", result, points)
    save_profile(saved, tmp_path)
    loaded = load_profile_named("bench A", tmp_path)
    assert loaded.seed_b == saved.seed_b
    assert loaded.robot == "px100" and len(loaded.points) == 7
    with pytest.raises(CalibrationError):
        load_profile_named("../etc", tmp_path)
