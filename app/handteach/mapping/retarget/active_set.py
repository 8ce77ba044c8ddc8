"""The QP's minimiser when a few constraints bind, exactly, from the exact step's own factor.

    min 1/2 x^T H x + c^T x   s.t.   lower <= x <= upper,   G x <= h

The exact step (``RetargetSolver._unconstrained_step``) declines when ``x_free = -H^-1 c``
breaks a constraint; most such steps bind one or two (a joint at its velocity or
acceleration cap, one clearance row). Then a primal active set finds the minimiser in a
few small solves on H's Cholesky factor: add the most broken constraint as an equality,

    x = x_free - H^-1 A_W^T lam,   (A_W H^-1 A_W^T) lam = A_W x_free - b_W,

drop any with a negative multiplier, repeat. Once no constraint is broken and every
multiplier is >= 0 the KKT conditions hold, so x is the QP's one minimiser (H is positive
definite), exact to rounding where an interior-point solver stops at its tolerance.

Constraints that depend on each other (fingers and hand against one face give clearance rows
that are nearly parallel; a joint at its cap and a row along that joint) make
``A_W H^-1 A_W^T`` singular. Then it gets a tiny Tikhonov term, ``+ eps I`` with eps a
``REGULARISATION`` fraction of its largest diagonal entry: the multipliers are those of
least norm, stationarity still holds exactly (x is built from them), and the working
constraints are met to ``eps lam``. The answer is then taken only after a KKT check (every
constraint met to ``REGULARISED_FEASIBLE_TOL``, every multiplier >= 0); any other case
(more iterations, a failed check) returns None and PIQP solves the step.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv, dpotrs

FloatArray = NDArray[np.float64]

FEASIBLE_TOL = 1e-12        # [rad, m]: a constraint broken by less is met (the command is clipped)
MULTIPLIER_TOL = -1e-13     # a multiplier above this counts as >= 0 (rounding at a weak bind)
REGULARISATION = 1e-11      # Tikhonov term on a singular A_W H^-1 A_W^T, relative to its diagonal
REGULARISED_FEASIBLE_TOL = 1e-9   # [rad, m]: how far a regularised step may miss a working constraint


class ActiveSetStep:
    """Constraints as rows ``a x <= b``: ``[I; -I; G]`` against ``[upper; -lower; h]``."""

    def __init__(self, n: int, max_rows: int, max_iterations: int = 12) -> None:
        self.n = n
        self.max_iterations = max_iterations
        self._A = np.zeros((2 * n + max_rows, n))
        self._A[:n] = np.eye(n)
        self._A[n: 2 * n] = -np.eye(n)
        self._b = np.zeros(2 * n + max_rows)
        self._eye = np.asfortranarray(np.eye(n))
        self._work = np.zeros(2 * n + max_rows, dtype=np.intp)
        self.iterations = 0          # of the last call (tests, profiling)
        self.regularised = False     # the last call needed the Tikhonov term (tests, profiling)
        self.working = np.zeros(0, dtype=np.intp)   # the last answer's binding rows

    def solve(self, factor: FloatArray, x_free: FloatArray, lower: FloatArray, upper: FloatArray,
              G: FloatArray | None, h: FloatArray | None,
              start: NDArray[np.intp] | None = None) -> FloatArray | None:
        """The minimiser, or None; ``factor`` is H's upper Cholesky factor (LAPACK dposv's).

        ``start``: rows to begin the working set with (the last step's, on a smooth motion
        most of them bind again): those that do not bind get a negative multiplier and leave,
        so the answer is the same, in fewer iterations. ``working`` holds the final set.

        Every row's ``A H^-1`` and ``A H^-1 A^T`` are formed once (n <= 7: two small products):
        an iteration then works on the multipliers alone, ``A x - b = r_0 - S[:, W] lam`` with
        ``r_0 = A x_free - b``, and x is formed once at the end (and checked against every row).
        """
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
        H_inv, info = dpotrs(factor, self._eye)
        if info != 0:
            return None
        AH_inv = A @ H_inv.T       # A H^-1; H^-1 is symmetric, and its C-ordered view multiplies quicker
        S = AH_inv @ A.T                          # A H^-1 A^T
        r0 = A @ x_free
        r0 -= b
        broken = r0.copy()
        # the working set as an index array (numpy indexes with an array far quicker than
        # with a list); W = work[:count]
        work = self._work
        count = 0
        if start is not None and start.size:
            start = start[start < rows]
            count = start.size
            work[:count] = start
        settle = count > 0        # the start set's multipliers first, then the usual iteration
        lam = np.zeros(0)
        self.regularised = regularised = False
        for iteration in range(self.max_iterations):
            if not settle:
                if count:
                    broken[work[:count]] = -np.inf
                j = int(broken.argmax())
                if not broken[j] > FEASIBLE_TOL:      # NaN fails too
                    self.iterations = iteration
                    self.regularised = regularised
                    self.working = work[:count].copy()
                    return self._checked(A, b, x_free, AH_inv, work[:count], lam)
                work[count] = j
                count += 1
            settle = False
            while True:
                W = work[:count]
                residual = r0.take(W)
                if count == 1:
                    s = float(S[work[0], work[0]])
                    if not s > 0.0:
                        return None
                    lam = residual / s
                else:
                    schur = S.take(W, 0).take(W, 1)
                    _, lam, info = dposv(schur, residual)
                    if info != 0:
                        # dependent constraints: the least-norm multipliers, checked at the end
                        schur.flat[:: count + 1] += REGULARISATION * float(schur.diagonal().max())
                        _, lam, info = dposv(schur, residual)
                        if info != 0:
                            return None
                        regularised = True
                k = int(lam.argmin())
                if lam[k] >= MULTIPLIER_TOL:
                    break
                work[k: count - 1] = work[k + 1: count].copy()     # drop it from the working set
                count -= 1
                if not count:
                    break
            if count == 1:           # the common case: one row of S (symmetric), no gather
                broken = r0 - float(lam[0]) * S[int(work[0])]
            else:
                broken = r0 - lam @ S.take(work[:count], 0) if count else r0.copy()
        return None

    def _checked(self, A: FloatArray, b: FloatArray, x_free: FloatArray, AH_inv: FloatArray,
                 working: NDArray[np.intp], lam: FloatArray) -> FloatArray | None:
        """x from the multipliers, if it meets every row (the working ones to eps lam when
        regularised, or to the rounding of a nearly singular solve): the KKT check."""
        if working.size == 1:
            x = x_free - float(lam[0]) * AH_inv[int(working[0])]
        else:
            x = x_free - lam @ AH_inv.take(working, 0) if working.size else x_free.copy()
        if not (A @ x - b).max() <= REGULARISED_FEASIBLE_TOL:    # NaN fails too
            return None
        return x
