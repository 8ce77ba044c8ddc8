"""Arm kinematics with Pinocchio, built from a robot profile.

The model covers the arm group only: gripper joints are locked (at the open width by
default), so ``q`` always has ``profile.dof`` entries in the profile's joint order.
Poses are 4x4 homogeneous transforms ``T_frame_to_base`` in the robot base frame [m].
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from handteach.robot.profile import RobotProfile

FloatArray = NDArray[np.float64]


def pitch_of(R_tool_to_base: FloatArray, axis: int = 0) -> float:
    """Downward pitch of a tool axis [rad]: 0 horizontal, +pi/2 pointing down."""
    x0, x1, x2 = (float(v) for v in R_tool_to_base[:, axis])
    return math.atan2(-x2, math.hypot(x0, x1))   # scalar math: this runs every control step


class RobotModel:
    """Forward kinematics, frame Jacobians and limits of one arm."""

    def __init__(self, profile: RobotProfile, gripper_width_m: float | None = None) -> None:
        self.profile = profile
        full = pin.buildModelFromUrdf(str(profile.urdf_path))
        width = profile.gripper.open_width_m if gripper_width_m is None else gripper_width_m
        finger_value = profile.gripper.joint_value(width)
        q_ref = pin.neutral(full)
        locked: list[int] = []
        for joint_name in full.names[1:]:
            joint_id = full.getJointId(joint_name)
            if joint_name in profile.arm_joints:
                continue
            locked.append(joint_id)
            if joint_name in profile.gripper.joints:
                q_ref[full.joints[joint_id].idx_q] = finger_value
        self.model = pin.buildReducedModel(full, locked, q_ref) if locked else full
        self.data = self.model.createData()
        # Pinocchio orders joints along the tree; map them to the profile's order.
        self._q_index = np.array(
            [self.model.joints[self.model.getJointId(j)].idx_q for j in profile.arm_joints], dtype=int
        )
        if self.model.nq != profile.dof:
            raise ValueError(f"{profile.name}: model has {self.model.nq} free joints, profile {profile.dof}")
        self.model.lowerPositionLimit[self._q_index] = profile.lower_rad
        self.model.upperPositionLimit[self._q_index] = profile.upper_rad
        self.model.velocityLimit[self._q_index] = profile.velocity_rad_s
        self._last_q: FloatArray | None = None

    # -- limits -------------------------------------------------------------------------
    @property
    def dof(self) -> int:
        return self.profile.dof

    @property
    def lower_rad(self) -> FloatArray:
        return self.profile.lower_rad

    @property
    def upper_rad(self) -> FloatArray:
        return self.profile.upper_rad

    def frame_names(self) -> list[str]:
        return [f.name for f in self.model.frames if f.type == pin.FrameType.BODY]

    # -- kinematics -----------------------------------------------------------------------
    def _pin_q(self, q: FloatArray) -> FloatArray:
        q_pin = np.empty(self.model.nq)
        q_pin[self._q_index] = q
        return q_pin

    def _update(self, q: FloatArray) -> None:
        q = np.asarray(q, dtype=float)
        if self._last_q is not None and np.array_equal(q, self._last_q):
            return
        pin.framesForwardKinematics(self.model, self.data, self._pin_q(q))
        self._last_q = q.copy()

    def frame_pose(self, q: FloatArray, frame: str | None = None) -> FloatArray:
        """T_frame_to_base (4x4) of a frame; the end effector when no frame is named."""
        self._update(q)
        frame_id = self.model.getFrameId(frame or self.profile.ee_frame)
        if frame_id >= self.model.nframes:
            raise KeyError(f"{self.profile.name} has no frame '{frame}'")
        return np.array(self.data.oMf[frame_id].homogeneous)

    def frame_position(self, q: FloatArray, frame: str | None = None) -> FloatArray:
        return self.frame_pose(q, frame)[:3, 3]

    def frame_jacobian(self, q: FloatArray, frame: str | None = None) -> FloatArray:
        """6 x dof Jacobian [linear; angular] of the frame origin, axes of the base frame."""
        frame_id = self.model.getFrameId(frame or self.profile.ee_frame)
        J = pin.computeFrameJacobian(
            self.model, self.data, self._pin_q(np.asarray(q, dtype=float)), frame_id,
            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
        )
        self._last_q = None  # computeFrameJacobian recomputes placements from its own q
        return np.asarray(J[:, self._q_index])


class LinkKinematics:
    """T_link_to_base of every URDF link, the fingers' included, from arm joints and a gripper width.

    :class:`RobotModel` locks the fingers (it plans for the arm); a picture of the arm needs
    them where the gripper is. Joints that are neither arm nor finger joints stay at zero.
    """

    def __init__(self, profile: RobotProfile) -> None:
        self.profile = profile
        self.model = pin.buildModelFromUrdf(str(profile.urdf_path))
        self.data = self.model.createData()
        missing = [j for j in (*profile.arm_joints, *profile.gripper.joints) if not self.model.existJointName(j)]
        if missing:
            raise ValueError(f"{profile.name}: the URDF has no joints {missing}")
        self._arm_index = np.array([self.model.joints[self.model.getJointId(j)].idx_q for j in profile.arm_joints],
                                   dtype=int)
        self._finger_index = np.array(
            [self.model.joints[self.model.getJointId(j)].idx_q for j in profile.gripper.joints], dtype=int)
        self._body_frames = {f.name: i for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY}

    @property
    def link_names(self) -> list[str]:
        return list(self._body_frames)

    def _update(self, q_rad: FloatArray, gripper_width_m: float) -> None:
        q = pin.neutral(self.model)
        q[self._arm_index] = np.asarray(q_rad, dtype=float).reshape(-1)
        q[self._finger_index] = self.profile.gripper.joint_value(float(gripper_width_m))
        pin.framesForwardKinematics(self.model, self.data, q)

    def link_poses(self, q_rad: FloatArray, gripper_width_m: float) -> dict[str, FloatArray]:
        """T_link_to_base (4x4) of every link."""
        self._update(q_rad, gripper_width_m)
        return {name: np.array(self.data.oMf[i].homogeneous) for name, i in self._body_frames.items()}

    def link_pose(self, q_rad: FloatArray, gripper_width_m: float, link: str) -> FloatArray:
        """T_link_to_base (4x4) of one link."""
        if link not in self._body_frames:
            raise KeyError(f"{self.profile.name} has no link '{link}'")
        self._update(q_rad, gripper_width_m)
        return np.array(self.data.oMf[self._body_frames[link]].homogeneous)
