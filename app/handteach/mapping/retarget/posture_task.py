"""Regulariser: stay near a reference posture (resolves redundancy, keeps H positive definite)."""

from __future__ import annotations

import numpy as np

from handteach.mapping.retarget.state import KinematicState
from handteach.mapping.retarget.task import FloatArray, Task, require_finite


class PostureTask(Task):
    identity_jacobian = True
    def __init__(self, q_reference_rad: FloatArray, cost: float = 1e-3, gain: float = 1.0) -> None:
        super().__init__(cost, gain)
        self.q_reference_rad = require_finite("reference posture", q_reference_rad).copy()

    def residual(self, state: KinematicState) -> FloatArray:
        return np.asarray(state.q_rad - self.q_reference_rad)

    def jacobian(self, state: KinematicState) -> FloatArray:
        return np.eye(state.dof)
