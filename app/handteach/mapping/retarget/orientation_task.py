"""Bring a frame's orientation to a target rotation (all three axes; the Panda)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from handteach.mapping.retarget.state import KinematicState
from handteach.mapping.retarget.task import FloatArray, Task, require_finite


class FrameOrientationTask(Task):
    """r = log3(R(q) R_target^T): the rotation vector [rad] from target to current, base axes.

    With base-aligned angular velocity w, R(q) moves as exp([w] dt) R, so
    dr/dq = Jlog3(R R_t^T)^T J_angular (left Jacobian inverse).
    """

    dim = 3

    def __init__(self, frame: str, cost: float = 1.0, gain: float = 1.0, lm_damping: float = 0.0) -> None:
        super().__init__(cost, gain, lm_damping)
        self.frame = frame
        self.R_target_to_base = np.eye(3)

    def set_target(self, R_target_to_base: FloatArray) -> None:
        R = require_finite("target rotation", R_target_to_base).reshape(3, 3)
        if abs(np.linalg.det(R) - 1.0) > 1e-3 or np.max(np.abs(R @ R.T - np.eye(3))) > 1e-3:
            raise ValueError("target rotation must be a rotation matrix")
        self.R_target_to_base = R.copy()

    def _relative(self, state: KinematicState) -> FloatArray:
        return state.frame_rotation(state.frame_id(self.frame)) @ self.R_target_to_base.T

    def residual(self, state: KinematicState) -> FloatArray:
        return np.asarray(pin.log3(self._relative(state)))

    def jacobian(self, state: KinematicState) -> FloatArray:
        J_angular = state.frame_jacobian(state.frame_id(self.frame))[3:]
        return np.asarray(pin.Jlog3(self._relative(state)).T @ J_angular)

    def fill(self, state: KinematicState, WJ_out: FloatArray, Wr_out: FloatArray) -> None:
        fid = state.frame_id(self.frame)
        E = state.frame_rotation(fid) @ self.R_target_to_base.T
        w = self.cost[0]
        np.matmul(pin.Jlog3(E).T, state.frame_jacobian(fid)[3:], out=WJ_out)
        WJ_out *= w
        np.multiply(pin.log3(E), w, out=Wr_out)
