"""A demo hand that moves its wrist along a Cartesian path, seen by a pinhole camera.

The Seed-B demo hand acts out joint poses through the inverse of the joint mapping. An arm
driven through the Cartesian mapping follows the wrist's motion in the camera frame mapped
by the workspace transform and the clutch, so this hand places its skeleton in front of a
pinhole camera (the pose estimator's default intrinsics) at the wrist position whose mapped
motion takes the tool along the planned path: ``p_cam = p_cam0 + R^T (p_tool - p_tool0) / s``.
The palm faces the camera throughout, so the tool keeps the orientation it had when the
clutch engaged. The pose estimator's PnP recovers the placed wrist exactly.
``pick_and_place_act`` builds the act of a scene's pick-and-place for any arm, from where
the arm stands.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from handteach.hand.landmarks import HandObservation, Landmark
from handteach.hand.pose import CameraIntrinsics
from handteach.mapping.workspace import WorkspaceTransform
from handteach.robot.kinematics import RobotModel
from handteach.robot.pick_place import CartesianTarget, cartesian_pick_and_place_targets
from handteach.robot.scene import Scene
from handteach.tracking.demo_hand import BGRImage, hand_skeleton_m, render_demo_frame

FloatArray = NDArray[np.float64]


def _smoothstep(u: float) -> float:
    u = float(np.clip(u, 0.0, 1.0))
    return u * u * (3.0 - 2.0 * u)


@dataclass(frozen=True)
class _Key:
    tool_m: FloatArray
    pinch: float
    activation: float
    move_s: float
    hold_s: float


class CartesianDemoHand:
    """Plays a Cartesian tool path as hand landmarks (``observation_at`` like :class:`DemoHand`)."""

    def __init__(self, targets: Sequence[CartesianTarget], tool_start_m: FloatArray,
                 transform: WorkspaceTransform,
                 wrist_start_cam_m: FloatArray | tuple[float, float, float] = (0.0, -0.04, 0.7),
                 image_size: tuple[int, int] = (640, 480), intrinsics: CameraIntrinsics | None = None,
                 lead_in_s: float = 1.0, handedness: str = "Right") -> None:
        if not targets:
            raise ValueError("a Cartesian demo needs at least one target")
        self.transform = transform
        self.image_size = image_size
        self.intrinsics = intrinsics or CameraIntrinsics.from_fov(image_size)
        self.handedness = handedness
        self.tool_start_m = np.asarray(tool_start_m, dtype=float).reshape(3)
        self.wrist_start_cam_m = np.asarray(wrist_start_cam_m, dtype=float).reshape(3)
        start = self.tool_start_m
        # a fist where the clutch will engage, then the fingers come up: the arm starts still
        keys = [_Key(start, 0.0, 0.0, 0.0, lead_in_s), _Key(start, 0.0, 1.0, 0.5, 0.3)]
        keys += [_Key(np.asarray(t.position_m, dtype=float), float(t.gripper_closed), float(t.active),
                      t.move_s, t.hold_s) for t in targets]
        self._keys = keys
        self._starts: list[float] = []
        t = 0.0
        for i, key in enumerate(keys):
            t += key.move_s if i > 0 else 0.0
            self._starts.append(t)        # the moment this key is reached
            t += key.hold_s
        self.duration_s = t

    def wrist_cam_m(self, tool_m: FloatArray) -> FloatArray:
        """The wrist position (camera frame) whose mapped motion puts the tool at ``tool_m``."""
        tf = self.transform
        return self.wrist_start_cam_m + tf.R_cam_to_base.T @ (np.asarray(tool_m, dtype=float) - self.tool_start_m) \
            / tf.scale

    def state_at(self, t_s: float) -> tuple[FloatArray, float, float]:
        """(tool position [m], pinch 0..1, activation 0..1) at script time t."""
        keys = self._keys
        index = 0
        for i, reached in enumerate(self._starts):
            if t_s >= reached - keys[i].move_s:
                index = i
        key = keys[index]
        prev = keys[index - 1] if index > 0 else key
        begin = self._starts[index] - key.move_s
        u = _smoothstep((t_s - begin) / key.move_s) if key.move_s > 0 else 1.0
        tool = (1.0 - u) * prev.tool_m + u * key.tool_m
        return tool, (1.0 - u) * prev.pinch + u * key.pinch, (1.0 - u) * prev.activation + u * key.activation

    def landmarks_at(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """(image_px (21, 3), world_m (21, 3)) of the hand at script time t."""
        tool, pinch, activation = self.state_at(t_s)
        world_m = hand_skeleton_m(pinch, activation)
        points_cam = world_m - world_m[Landmark.WRIST] + self.wrist_cam_m(tool)
        K = self.intrinsics
        image_px = np.empty_like(points_cam)
        image_px[:, :2] = K.project(points_cam)
        wrist_z = points_cam[Landmark.WRIST, 2]
        # MediaPipe's z: depth relative to the wrist, in about the x pixel scale
        image_px[:, 2] = (points_cam[:, 2] - wrist_z) * K.fx_px / wrist_z
        return image_px, world_m

    def observation_at(self, t_s: float, capture_time_s: float, frame_index: int = -1) -> HandObservation:
        image_px, world_m = self.landmarks_at(t_s)
        return HandObservation(image_px, world_m, self.handedness, 1.0, capture_time_s, self.image_size, frame_index)

    def render(self, observation: HandObservation | None) -> BGRImage:
        """A preview frame: the hand's skeleton as the camera sees it."""
        return render_demo_frame(observation, self.image_size)


def pick_and_place_act(robot: RobotModel, scene: Scene, q_start_rad: FloatArray,
                       transform: WorkspaceTransform, image_size: tuple[int, int] = (640, 480),
                       time_scale: float = 1.0) -> CartesianDemoHand:
    """The hand that acts out the scene's pick-and-place (its cube onto its target) through the
    Cartesian mapping, for an arm that stands at ``q_start_rad`` when the clutch engages.
    ``time_scale`` stretches (> 1) or quickens (< 1) every move and hold of the act.

    Raises KeyError / ValueError for a scene without a cube or a target."""
    if not time_scale > 0:
        raise ValueError(f"time_scale must be positive, not {time_scale}")
    targets = [replace(t, move_s=t.move_s * time_scale, hold_s=t.hold_s * time_scale)
               for t in cartesian_pick_and_place_targets(scene)]
    tool_start_m = robot.frame_pose(np.asarray(q_start_rad, dtype=float))[:3, 3]
    return CartesianDemoHand(targets, tool_start_m, transform, image_size=image_size)
