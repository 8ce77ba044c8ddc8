"""The QP's minimiser when a few constraints bind, exactly, from the exact step's own factor.

    min 1/2 x^T H x + c^T x   s.t.   lower <= x <= upper,   G x <= h

The exact step (``RetargetSolver._unconstrained_step``) declines when ``x_free = -H^-1 c``
breaks a constraint; most such steps bind one or two (a joint at its velocity or
acceleration cap, one clearance row). Then a primal active set finds the minimiser in a
few small solves on H's Cholesky factor: add the most broken constraint as an equality,

    x = x_free - H^-1 A_W^T lam,   (A_W H^-1 A_W^T) lam = A_W x_free - b_W,

drop any with a negative multiplier, repeat. Once no constraint is broken and every
multiplier is >= 0 the KKT conditions hold, so x is the QP's one minimiser (H is positive
definite), exact to rounding where an interior-point solver stops at its tolerance. Any
other case (more iterations, dependent constraints) returns None and PIQP solves the step.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv, dpotrs

FloatArray = NDArray[np.float64]

FEASIBLE_TOL = 1e-12        # [rad, m]: a constraint broken by less is met (the command is clipped)
MULTIPLIER_TOL = -1e-13     # a multiplier above this counts as >= 0 (rounding at a weak bind)


class ActiveSetStep:
    """Constraints as rows ``a x <= b``: ``[I; -I; G]`` against ``[upper; -lower; h]``."""

    def __init__(self, n: int, max_rows: int, max_iterations: int = 6) -> None:
        self.n = n
        self.max_iterations = max_iterations
        self._A = np.zeros((2 * n + max_rows, n))
        self._A[:n] = np.eye(n)
        self._A[n: 2 * n] = -np.eye(n)
        self._b = np.zeros(2 * n + max_rows)
        self.iterations = 0          # of the last call (tests, profiling)

    def solve(self, factor: FloatArray, x_free: FloatArray, lower: FloatArray, upper: FloatArray,
              G: FloatArray | None, h: FloatArray | None) -> FloatArray | None:
        """The minimiser, or None; ``factor`` is H's upper Cholesky factor (LAPACK dposv's)."""
        n = self.n
        m = 0 if G is None else G.shape[0]
        rows = 2 * n + m
        if rows > self._A.shape[0]:
            return None
        A, b = self._A[:rows], self._b[:rows]
        b[:n] = upper
        np.negative(lower, out=b[n: 2 * n])
        if G is not None and h is not None:
            A[2 * n:] = G
            b[2 * n:] = h
        working: list[int] = []
        x = x_free
        for iteration in range(self.max_iterations):
            broken = A @ x - b
            if working:
                broken[working] = -np.inf
            j = int(broken.argmax())
            if not broken[j] > FEASIBLE_TOL:      # NaN fails too
                self.iterations = iteration
                return x if np.isfinite(x).all() else None
            working.append(j)
            while True:
                A_w = A[working]
                Y, info = dpotrs(factor, A_w.T)      # H^-1 A_W^T
                if info != 0:
                    return None
                residual = A_w @ x_free - b[working]
                if len(working) == 1:
                    s = float(A_w[0] @ Y[:, 0])
                    if not s > 0.0:
                        return None
                    lam = residual / s
                else:
                    _, lam, info = dposv(A_w @ Y, residual)
                    if info != 0:
                        return None        # dependent constraints: PIQP's case
                k = int(lam.argmin())
                if lam[k] >= MULTIPLIER_TOL:
                    break
                del working[k]
                if not working:
                    break
            x = x_free - Y @ lam if working else x_free
        return None
