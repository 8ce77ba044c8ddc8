"""Smoothness: penalise the change of joint velocity between steps (low acceleration)."""

from __future__ import annotations

import numpy as np

from handteach.mapping.retarget.state import KinematicState
from handteach.mapping.retarget.task import FloatArray, Task


class SmoothnessTask(Task):
    """r = -dq_prev: the step ``dq`` is pulled towards the previous step (|dq - dq_prev|^2)."""
    identity_jacobian = True

    def __init__(self, cost: float = 1e-2) -> None:
        super().__init__(cost, gain=1.0)
        self.dq_prev_rad = np.zeros(0)

    def residual(self, state: KinematicState) -> FloatArray:
        if self.dq_prev_rad.size != state.dof:
            return np.zeros(state.dof)
        return -self.dq_prev_rad

    def jacobian(self, state: KinematicState) -> FloatArray:
        return np.eye(state.dof)
