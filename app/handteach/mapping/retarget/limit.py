"""Base of the retargeting limits: bounds on the step ``dq`` over one period ``dt``.

``v_prev_rad_s`` is the joint velocity of the previous step (what acceleration limits need).

Joint limits are boxes ``lower <= dq <= upper``; pink writes them as ``G dq <= h``, which
``compute_qp_inequalities`` also returns, but the solver passes boxes to PIQP directly
(cheaper than general rows).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from handteach.mapping.retarget.state import KinematicState

FloatArray = NDArray[np.float64]


class Limit(ABC):
    @abstractmethod
    def step_bounds(self, state: KinematicState, v_prev_rad_s: FloatArray, dt_s: float) -> tuple[
            FloatArray, FloatArray]:
        """(lower, upper) bounds of this period's joint step [rad]."""

    def compute_qp_inequalities(self, state: KinematicState, v_prev_rad_s: FloatArray, dt_s: float) -> tuple[
            FloatArray, FloatArray]:
        """The same bounds as ``G dq <= h`` with G = [I; -I]."""
        lower, upper = self.step_bounds(state, v_prev_rad_s, dt_s)
        n = lower.size
        G = np.vstack([np.eye(n), -np.eye(n)])
        h = np.concatenate([upper, -lower])
        return G, h
