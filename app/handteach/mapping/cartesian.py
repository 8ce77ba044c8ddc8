"""The Cartesian mapping: hand observation → wrist pose → workspace → clutch → QP → ArmCommand.

Selectable in the live loop beside the Seed-B joint mapping (both implement
:class:`handteach.mapping.base.Mapping`). The clutch follows Seed B's activation pose: while
a middle, ring or pinky tip is raised the arm follows; lowering them releases the clutch
(the arm holds), raising them again re-anchors the hand to wherever the arm is.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from handteach.hand.features import HandFeatures, compute_features
from handteach.hand.landmarks import HandObservation, Landmark
from handteach.hand.pose import CameraIntrinsics, HandPose, HandPoseEstimator
from handteach.mapping.base import ArmCommand, FloatArray
from handteach.mapping.pinch import PinchConfig, PinchGripper
from handteach.mapping.retarget.held_object import HeldObject
from handteach.mapping.retarget.retargeter import RetargetConfig, Retargeter
from handteach.mapping.workspace import Clutch, WorkspaceTransform
from handteach.robot.grasp import GraspRecommendation, GraspRecommender
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene


@dataclass(frozen=True)
class CartesianConfig:
    # the hand may come within 5 mm of obstacles (to pick the cube off its platform)
    retarget: RetargetConfig = field(default_factory=lambda: RetargetConfig(gripper_clearance_m=0.005))
    # pinch as features.pinch_ratio (|P4-P8| / |P9-P0|): the same at any distance to the camera
    pinch: PinchConfig = field(default_factory=lambda: PinchConfig(
        closed_pinch_m=0.25, open_pinch_m=1.0, close_below_m=0.32, open_above_m=0.42))
    use_activation_pose: bool = True     # the gesture works the clutch (else: always engaged)
    min_dt_s: float = 1.0 / 120.0        # frame intervals outside these are clamped
    max_dt_s: float = 0.1
    # the command stream restarts from the arm's pose when the two drift this far apart
    # (the arm was stopped, or the loop rate-limited our commands)
    resync_rad: float = 0.1


class CartesianMapping:
    name = "cartesian"

    def __init__(self, profile: RobotProfile, scene: Scene | None = None,
                 transform: WorkspaceTransform | None = None, intrinsics: CameraIntrinsics | None = None,
                 config: CartesianConfig | None = None, robot: RobotModel | None = None) -> None:
        self.profile = profile
        self.config = config or CartesianConfig()
        self.robot = robot or RobotModel(profile)
        self.scene = scene
        self.retargeter = Retargeter(self.robot, scene, self.config.retarget)
        self.estimator = HandPoseEstimator(intrinsics)
        self.clutch = Clutch(transform)
        self.gripper = PinchGripper(profile.gripper, continuous=profile.dof >= 6, config=self.config.pinch)
        self.recommender = (GraspRecommender(scene, profile.gripper.open_width_m)
                            if scene is not None and scene.graspables else None)
        self.clutch_enabled = True           # the GUI may release the clutch by hand
        self.last_pose: HandPose | None = None
        self.last_target: FloatArray | None = None
        self.last_recommendation: GraspRecommendation | None = None
        self._last_capture_s: float | None = None
        if self.retargeter.collision is not None and scene is not None:
            # the gripper must reach around what it picks up; the rest of the arm keeps clear
            for obj in scene.graspables:
                self.retargeter.collision.set_gripper_may_touch(obj.name, True)

    @property
    def transform(self) -> WorkspaceTransform:
        return self.clutch.transform

    def set_transform(self, transform: WorkspaceTransform) -> None:
        """A new calibration; the clutch re-anchors on the next observation."""
        self.clutch = Clutch(transform)

    def set_held_object(self, held: HeldObject | None) -> None:
        """An object in the gripper (the grasp-wrench constraint on) or None (off)."""
        self.retargeter.set_held_object(held)

    @property
    def grasp_margin(self) -> float | None:
        """The GWS margin of the last step; None while nothing is held."""
        return self.retargeter.grasp_margin

    def reset(self, q_current_rad: FloatArray) -> None:
        self.retargeter.reset(np.asarray(q_current_rad, dtype=float))
        self.clutch.disengage()
        self.gripper.reset()
        self.estimator.reset()
        self._last_capture_s = None

    def _dt(self, capture_time_s: float) -> float:
        c = self.config
        last, self._last_capture_s = self._last_capture_s, capture_time_s
        if last is None or not np.isfinite(capture_time_s):
            return self.retargeter.config.dt_s
        return float(np.clip(capture_time_s - last, c.min_dt_s, c.max_dt_s))

    def map(self, observation: HandObservation, q_current_rad: FloatArray,
            features: HandFeatures | None = None) -> ArmCommand | None:
        if features is None and not observation.is_valid():
            return None
        q_current = np.asarray(q_current_rad, dtype=float)
        if q_current.shape != (self.profile.dof,) or not np.all(np.isfinite(q_current)):
            return None
        if features is None:
            features = compute_features(observation)
        if not self.clutch_enabled or (self.config.use_activation_pose and not features.active):
            if self.clutch.engaged:
                # released: the arm holds where it is, so the command stream restarts there at rest
                self.clutch.disengage()
                self.retargeter.reset(q_current)
            self._last_capture_s = None
            return None
        pose = self.estimator.estimate(observation)
        if pose is None:
            return None
        self.last_pose = pose
        if np.max(np.abs(q_current - self.retargeter.q_rad)) > self.config.resync_rad:
            self.retargeter.reset(q_current)
            self.clutch.disengage()
        if not self.clutch.engaged:
            # re-anchor to where the command stream is, so the first target is "stay here"
            self.clutch.engage(pose.wrist_cam_m, pose.R_hand_to_cam, self.retargeter.ee_pose())
        target = self.clutch.target(pose.wrist_cam_m, pose.R_hand_to_cam)
        if target is None:
            return None
        try:
            self.retargeter.set_target(target)
        except ValueError:
            return None  # a non-finite target: keep the last one, send nothing
        self.last_target = target
        result = self.retargeter.step(self._dt(observation.capture_time_s))
        closed, width = self.gripper.update(features.pinch_ratio)
        if self.recommender is not None:
            thumb = self.clutch.map_point(pose.point_cam_m(Landmark.THUMB_TIP))
            index = self.clutch.map_point(pose.point_cam_m(Landmark.INDEX_TIP))
            self.last_recommendation = self.recommender.recommend(thumb, index)
        return ArmCommand(
            q_rad=result.q_rad.copy(),
            gripper_closed=closed,
            gripper_width_m=width if self.gripper.continuous else None,
            capture_time_s=observation.capture_time_s,
        )
