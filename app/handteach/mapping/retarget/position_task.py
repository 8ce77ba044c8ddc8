"""Bring a frame's origin to a target position [m, base frame]."""

from __future__ import annotations

import numpy as np

from handteach.mapping.retarget.state import KinematicState
from handteach.mapping.retarget.task import FloatArray, Task, require_finite


class FramePositionTask(Task):
    """r = p(q) - p_target, J = the frame's linear Jacobian."""

    dim = 3

    def __init__(self, frame: str, cost: float = 1.0, gain: float = 1.0, lm_damping: float = 0.0) -> None:
        super().__init__(cost, gain, lm_damping)
        self.frame = frame
        self.target_m = np.zeros(3)

    def set_target(self, position_m: FloatArray) -> None:
        self.target_m = require_finite("target position", position_m).reshape(3).copy()

    def residual(self, state: KinematicState) -> FloatArray:
        return state.frame_translation(state.frame_id(self.frame)) - self.target_m

    def jacobian(self, state: KinematicState) -> FloatArray:
        return state.frame_jacobian(state.frame_id(self.frame))[:3]

    def fill(self, state: KinematicState, WJ_out: FloatArray, Wr_out: FloatArray) -> None:
        fid = state.frame_id(self.frame)
        w = self.cost[0]
        np.multiply(state.frame_jacobian(fid)[:3], w, out=WJ_out)
        np.subtract(state.frame_translation(fid), self.target_m, out=Wr_out)
        Wr_out *= w
