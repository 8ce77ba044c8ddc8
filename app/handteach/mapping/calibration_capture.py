"""The capture sequence of a calibration, shared by the wizard and ``handteach calibrate``.

Observations go in one at a time (from any camera, video or the demo hand); the sequence
prompts one place after another, captures each once the hand has held still for
``hold_s``, refuses a capture at a place already taken, and knows when every prompt is
done. :func:`fit_report` turns the fit into the figures both front ends show: residuals
per point in pixels and millimetres, the joint ranges and the camera → workspace transform.
No Qt here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from handteach.hand.features import HandFeatures, compute_features
from handteach.hand.landmarks import HandObservation
from handteach.mapping.calibration import (
    SEED_B_AXES,
    CalibrationError,
    CalibrationPoint,
    CalibrationPrompt,
    CalibrationResult,
    SteadyCapture,
    calibration_prompts,
    check_new_point,
    joint_points,
    seed_b_joint_indices,
)
from handteach.mapping.seed_b import SeedBMapping
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import RobotProfile

FloatArray = np.ndarray


@dataclass(frozen=True)
class CaptureEvent:
    """What one observation did: a status for the operator, the countdown, and either a new
    point or a refusal (the message says what to do)."""

    status: str
    seconds_left: float
    hand_seen: bool
    point: CalibrationPoint | None = None
    refused: str = ""


class CaptureSequence:
    """Prompt → steady hand → point, for every prompt of an arm, in order."""

    def __init__(self, profile: RobotProfile, hold_s: float = 1.0, model: RobotModel | None = None) -> None:
        self.profile = profile
        self.model = model or RobotModel(profile)
        self.prompts: list[CalibrationPrompt] = calibration_prompts(profile)
        self.points: list[CalibrationPoint] = []
        self.steady = SteadyCapture(hold_s=hold_s)

    @property
    def index(self) -> int:
        """The prompt being captured now (== len(prompts) once complete)."""
        return len(self.points)

    @property
    def complete(self) -> bool:
        return self.index >= len(self.prompts)

    @property
    def current_prompt(self) -> CalibrationPrompt | None:
        return None if self.complete else self.prompts[self.index]

    def redo_last(self) -> bool:
        """Forget the last point (it is prompted again); False when there is none."""
        self.steady.reset()
        if not self.points:
            return False
        self.points.pop()
        return True

    def restart(self) -> None:
        self.points.clear()
        self.steady.reset()

    def feed(self, observation: HandObservation | None, time_s: float) -> CaptureEvent:
        if self.complete:
            return CaptureEvent("all points captured", 0.0, observation is not None)
        valid = observation is not None and observation.is_valid()
        features = compute_features(observation) if valid and observation is not None else None
        wrist = _wrist_cam_m(observation) if features is not None and observation is not None else None
        status, left_s, captured = self.steady.update(features, time_s, wrist)
        if captured is None or observation is None:
            return CaptureEvent(status, left_s, features is not None)
        mean, wrist_mean = captured
        prompt = self.prompts[self.index]
        point = CalibrationPoint(prompt, mean[:2].copy(), float(mean[2]), observation.image_size, wrist_mean,
                                 self.model.frame_position(prompt.q_rad))
        try:
            check_new_point(self.points, point)
        except CalibrationError as exc:
            return CaptureEvent("refused", self.steady.hold_s, True, refused=str(exc))
        self.points.append(point)
        return CaptureEvent(f"point {self.index} captured", 0.0, True, point=point)


def _wrist_cam_m(observation: HandObservation) -> FloatArray | None:
    """The wrist in the camera frame, for the Cartesian fit (None when it cannot be estimated).
    A fresh estimator each frame: the steady hand needs no tracking across frames."""
    try:
        from handteach.hand.pose import HandPoseEstimator

        pose = HandPoseEstimator().estimate(observation)
    except Exception:
        return None
    return None if pose is None else np.asarray(pose.wrist_cam_m, dtype=float)


# -- the figures of a fit -----------------------------------------------------------------------
@dataclass(frozen=True)
class PointResidual:
    index: int                # 1-based, as the prompts are numbered
    prompt: str
    residual_px: float        # captured hand features vs the features the fit gives the prompted pose
    residual_mm: float        # gripper at the fitted mapping's pose vs at the prompted pose
    residual_rad: float       # RMS over waist, shoulder, elbow


def point_residuals(points: list[CalibrationPoint], result: CalibrationResult, profile: RobotProfile,
                    model: RobotModel | None = None) -> list[PointResidual]:
    model = model or RobotModel(profile)
    points = joint_points(points)
    mapping = SeedBMapping(result.joint.config)
    config = result.joint.config
    indices = seed_b_joint_indices(profile)
    ranges = {"center_x": (config.center_x_px, config.waist_rad), "prof": (config.prof_px, config.shoulder_rad),
              "center_y": (config.center_y_px, config.elbow_rad)}
    out = []
    for i, (p, rms) in enumerate(zip(points, result.joint.per_point_rad, strict=True), start=1):
        # pixels: where the fitted line wants the hand for the prompted joints (unclipped)
        d_px = []
        for (_, feature), j in zip(SEED_B_AXES, indices, strict=True):
            (x0, x1), (q0, q1) = ranges[feature]
            x_want = x0 + (p.prompt.q_rad[j] - q0) / (q1 - q0) * (x1 - x0)
            d_px.append(p.feature(feature) - x_want)
        # millimetres: the gripper where the fitted mapping puts it vs where the prompt asked
        q_fit = p.prompt.q_rad.copy()
        q_line = _joints_from(mapping, p)
        for k, j in enumerate(indices):
            q_fit[j] = q_line[k]
        q_fit = profile.clip(q_fit)
        d_m = float(np.linalg.norm(model.frame_position(q_fit) - model.frame_position(p.prompt.q_rad)))
        out.append(PointResidual(i, p.prompt.text, float(np.linalg.norm(d_px)), d_m * 1000.0, float(rms)))
    return out


def seed_b_arm_pose(mapping: SeedBMapping, features: HandFeatures, profile: RobotProfile) -> FloatArray:
    """The whole arm's pose a calibrated Seed-B mapping gives a hand: its waist, shoulder and
    elbow on the arm's own joints, the other joints at home, clipped to the limits."""
    line = SeedBMapping(mapping.config).joints_for_features(features)
    q = profile.home_rad.copy()
    q[seed_b_joint_indices(profile)] = line[:3]
    return profile.clip(q)


def _joints_from(mapping: SeedBMapping, point: CalibrationPoint) -> FloatArray:
    c = mapping.config_for(point.image_size)

    def line(x: float, src: tuple[float, float], dst: tuple[float, float]) -> float:
        return dst[0] + (x - src[0]) / (src[1] - src[0]) * (dst[1] - dst[0])

    return np.array([line(float(point.center_px[0]), c.center_x_px, c.waist_rad),
                     line(point.prof_px, c.prof_px, c.shoulder_rad),
                     line(float(point.center_px[1]), c.center_y_px, c.elbow_rad)])


def fit_report(points: list[CalibrationPoint], result: CalibrationResult, profile: RobotProfile,
               model: RobotModel | None = None) -> dict[str, Any]:
    """The fit as plain data (the ``--json`` of ``handteach calibrate``, the wizard's table)."""
    residuals = point_residuals(points, result, profile, model)
    c = result.joint.config
    indices = seed_b_joint_indices(profile)
    joint_ranges = {}
    for (axis, feature), j, (hand, joint) in zip(
            SEED_B_AXES, indices,
            [(c.center_x_px, c.waist_rad), (c.prof_px, c.shoulder_rad), (c.center_y_px, c.elbow_rad)], strict=True):
        joint_ranges[profile.arm_joints[j]] = {"axis": axis, "hand_feature": feature,
                                               "hand_px": [float(hand[0]), float(hand[1])],
                                               "joint_rad": [float(joint[0]), float(joint[1])]}
    cart = result.cartesian
    space = [p for p in points if p.prompt.hand_space]
    space_residuals_mm = ([float(r) * 1000.0 for r in cart.residuals_m] if cart is not None and space
                          else [None] * len(space))
    first_space_index = len(joint_points(points)) + 1
    return {
        "robot": profile.name,
        "points": [{"index": r.index, "prompt": r.prompt, "residual_px": r.residual_px,
                    "residual_mm": r.residual_mm, "residual_rad": r.residual_rad} for r in residuals],
        "residual_px_max": max(r.residual_px for r in residuals),
        "residual_mm_max": max(r.residual_mm for r in residuals),
        "joint_rms_rad": result.joint.rms_rad,
        "joint_ranges": joint_ranges,
        "image_size": list(c.image_size),
        "camera_to_workspace": None if cart is None else {
            **cart.transform.to_dict(), "rms_mm": cart.rms_m * 1000.0,
            "residuals_mm": [float(v) * 1000.0 for v in cart.residuals_m]},
        "camera_to_workspace_note": result.cartesian_note,
        # the Cartesian fit's points: where the wrist was seen, and how far the fit maps it from the gripper
        "hand_space_points": [
            {"index": i, "prompt": p.prompt.text, "residual_mm": r,
             "wrist_cam_m": None if p.wrist_cam_m is None else [float(v) for v in p.wrist_cam_m]}
            for i, (p, r) in enumerate(zip(space, space_residuals_mm, strict=True), start=first_space_index)],
    }
