"""Base of the retargeting objectives: a residual r(q) and its Jacobian dr/dq.

As in pink, a task asks the next step ``dq`` to make ``J dq + gain * r`` vanish, weighted
by ``cost``: ``min |W (J dq + gain r)|^2 + mu |dq|^2`` with Levenberg-Marquardt damping
``mu = lm_damping * |W r|^2`` (large errors give small, safe steps). Its QP piece is
``H = (WJ)^T WJ + mu I`` and ``c = gain (WJ)^T W r``.

The solver's fast path asks each task to write ``WJ`` and ``W r`` into rows of one
preallocated matrix (``fill``), so H comes from a single matrix product.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from handteach.mapping.retarget.state import KinematicState

FloatArray = NDArray[np.float64]


def require_finite(name: str, value: FloatArray) -> FloatArray:
    array = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    return array


class Task(ABC):
    """One weighted objective of the retargeting QP."""

    dim: int = 0                 # rows of the residual (0: one per joint)
    identity_jacobian = False    # J = I: the solver adds it to H's diagonal directly

    def __init__(self, cost: float | FloatArray, gain: float = 1.0, lm_damping: float = 0.0) -> None:
        self.cost = np.atleast_1d(np.asarray(cost, dtype=float))
        self.gain = float(gain)
        self.lm_damping = float(lm_damping)

    @abstractmethod
    def residual(self, state: KinematicState) -> FloatArray:
        """r(q): what the task wants to be zero."""

    @abstractmethod
    def jacobian(self, state: KinematicState) -> FloatArray:
        """dr/dq at the state's configuration, rows like ``residual``."""

    def fill(self, state: KinematicState, WJ_out: FloatArray, Wr_out: FloatArray) -> None:
        """Write the weighted Jacobian and residual into preallocated rows."""
        np.multiply(self.cost[:, None], self.jacobian(state), out=WJ_out)
        np.multiply(self.cost, self.residual(state), out=Wr_out)

    def compute_qp_objective(self, state: KinematicState) -> tuple[FloatArray, FloatArray]:
        """(H, c) over the step dq."""
        r = self.residual(state)
        J = self.jacobian(state)
        cost = np.broadcast_to(self.cost, r.shape)
        WJ = cost[:, None] * J
        Wr = cost * r
        H = WJ.T @ WJ
        c = self.gain * (WJ.T @ Wr)
        if self.lm_damping > 0.0:
            H[np.diag_indices_from(H)] += self.lm_damping * float(Wr @ Wr)
        return H, c
