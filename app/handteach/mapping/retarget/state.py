"""One forward-kinematics pass per solver step, shared by every task and limit."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from handteach.robot.kinematics import RobotModel

FloatArray = NDArray[np.float64]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class KinematicState:
    """Joint placements and Jacobians of one configuration (profile joint order).

    ``update(q)`` runs a single ``computeJointJacobians`` (which includes forward
    kinematics); frame poses and Jacobians are then read without recomputation.
    Jacobians are 6 x dof [linear; angular], axes of the base frame.
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        index = np.asarray(robot._q_index, dtype=int)
        # Pinocchio's joint order equals the profile's for the arms shipped; keep the
        # general permutation for any other arm.
        self._perm: NDArray[np.int_] | None = None if np.array_equal(index, np.arange(index.size)) else index
        self.pinocchio_order = self._perm is None     # Jacobian columns need no permutation
        self.q_rad = np.zeros(robot.dof)
        self._frame_ids: dict[str, int] = {}
        # per-configuration caches: tasks on one frame share its pose and Jacobian
        self._jacobians: dict[int, FloatArray] = {}
        self._translations: dict[int, FloatArray] = {}
        self._rotations: dict[int, FloatArray] = {}

    @property
    def dof(self) -> int:
        return int(self.q_rad.size)

    def frame_id(self, frame: str) -> int:
        fid = self._frame_ids.get(frame)
        if fid is None:
            if not self.model.existFrame(frame):
                raise KeyError(f"{self.robot.profile.name} has no frame '{frame}'")
            fid = int(self.model.getFrameId(frame))
            self._frame_ids[frame] = fid
        return fid

    def _to_pin(self, q: FloatArray) -> FloatArray:
        if self._perm is None:
            return q
        q_pin = np.empty_like(q)
        q_pin[self._perm] = q
        return q_pin

    def _from_pin_cols(self, J: FloatArray) -> FloatArray:
        return J if self._perm is None else J[:, self._perm]

    def from_pin_columns(self, M: FloatArray) -> FloatArray:
        """Columns in Pinocchio's velocity order (a Jacobian's) put in profile joint order."""
        return self._from_pin_cols(M)

    def update(self, q_rad: FloatArray, copy: bool = True) -> None:
        """Kinematics at q; ``copy=False`` keeps the caller's array (it must not change it)."""
        self.q_rad = np.array(q_rad, dtype=float) if copy else q_rad
        pin.computeJointJacobians(self.model, self.data, self._to_pin(self.q_rad))
        pin.updateFramePlacements(self.model, self.data)
        self._jacobians.clear()
        self._translations.clear()
        self._rotations.clear()

    def frame_pose(self, frame_id: int) -> pin.SE3:
        return self.data.oMf[frame_id]

    def frame_translation(self, frame_id: int) -> FloatArray:
        t = self._translations.get(frame_id)
        if t is None:
            t = self._translations[frame_id] = self.data.oMf[frame_id].translation
        return t

    def frame_rotation(self, frame_id: int) -> FloatArray:
        R = self._rotations.get(frame_id)
        if R is None:
            R = self._rotations[frame_id] = self.data.oMf[frame_id].rotation
        return R

    def frame_jacobian(self, frame_id: int) -> FloatArray:
        J = self._jacobians.get(frame_id)
        if J is None:
            J = self._jacobians[frame_id] = self._from_pin_cols(
                pin.getFrameJacobian(self.model, self.data, frame_id, _LWA))
        return J

    def joint_jacobian(self, joint_id: int) -> FloatArray:
        """Jacobian of a joint frame's origin (base-aligned axes)."""
        return self._from_pin_cols(pin.getJointJacobian(self.model, self.data, joint_id, _LWA))


    def world_jacobian(self) -> FloatArray:
        """All joints' Jacobian columns, 6 x dof [v at the base origin; w], base frame.

        A point p of a body moves at ``v + w x p`` when only the joints that carry the body
        turn: the caller masks out the other columns. Read-only (Pinocchio's own array).
        """
        return self._from_pin_cols(self.data.J)

    def point_direction_row(self, joint_id: int, point_m: FloatArray, direction: FloatArray) -> FloatArray:
        """n^T J_point: the rate of a point's motion along a direction (1 x dof), in one product.

        n . (v_o + w x r) = n . v_o + (r x n) . w, r from the joint origin to the point.
        """
        J = self.joint_jacobian(joint_id)
        rx, ry, rz = (point_m - self.data.oMi[joint_id].translation).tolist()
        nx, ny, nz = direction.tolist()
        weights = np.array([nx, ny, nz, ry * nz - rz * ny, rz * nx - rx * nz, rx * ny - ry * nx])
        return np.asarray(weights @ J)
