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

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv, dpotrs

FloatArray = NDArray[np.float64]

FEASIBLE_TOL = 1e-12        # [rad, m]: a constraint broken by less is met (the command is clipped)
MULTIPLIER_TOL = -1e-13     # a multiplier above this counts as >= 0 (rounding at a weak bind)
REGULARISATION = 1e-11      # Tikhonov term on a singular A_W H^-1 A_W^T, relative to its diagonal
REGULARISED_FEASIBLE_TOL = 1e-9   # [rad, m]: how far a regularised step may miss a working constraint

_NONE = np.zeros(0)         # no multipliers (read only)


class ActiveSetStep:
    """Constraints as rows ``a x <= b``: ``[I; -I; G]`` against ``[upper; -lower; h]``."""

    def __init__(self, n: int, max_rows: int, max_iterations: int = 12) -> None:
        self.n = n
        self.max_iterations = max_iterations
        self._A = np.zeros((2 * n + max_rows, n))
        self._A[:n] = np.eye(n)
        self._A[n: 2 * n] = -np.eye(n)
        self._b = np.zeros(2 * n + max_rows)
        self._work = np.zeros(2 * n + max_rows, dtype=np.intp)
        self.iterations = 0          # of the last call (tests, profiling)
        self.regularised = False     # the last call needed the Tikhonov term (tests, profiling)
        self.working: list[int] = []   # the last answer's binding rows

    def solve(self, factor: FloatArray, x_free: FloatArray, lower: FloatArray, upper: FloatArray,
              G: FloatArray | None, h: FloatArray | None,
              start: Iterable[int] | None = None) -> FloatArray | None:
        """The minimiser, or None; ``factor`` is H's upper Cholesky factor (LAPACK dposv's).

        ``start``: rows to begin the working set with (the last step's, on a smooth motion
        most of them bind again): those that do not bind get a negative multiplier and leave,
        so the answer is the same, in fewer iterations. ``working`` holds the final set.

        Every row's ``A H^-1`` and ``A H^-1 A^T`` are formed once (one solve, one small product):
        the multipliers come from ``r_0 = A x_free - b`` and the Schur blocks of ``S``. Each
        iteration then forms x itself and its residual ``A x - b``: the next row to add is read
        from it, and the last one is the KKT check of the x returned.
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
        return self.solve_rows(factor, x_free, A, b, A @ x_free - b, start)

    def solve_rows(self, factor: FloatArray, x_free: FloatArray, A: FloatArray, b: FloatArray,
                   r0: FloatArray, start: Iterable[int] | None = None) -> FloatArray | None:
        """``solve`` on rows already stacked: ``A`` (C-ordered) is ``[I; -I; G]``, ``b`` is
        ``[upper; -lower; h]`` and ``r0 = A x_free - b``, which the caller computed anyway
        (the exact step's test); none of them is changed."""
        rows = A.shape[0]
        if rows > self._work.size:
            return None
        # H^-1 A^T from the factor in one LAPACK call (A^T is column-major as it is, no copy)
        H_inv_At, info = dpotrs(factor, A.T)
        if info != 0:
            return None
        AH_inv = H_inv_At.T        # A H^-1 (H^-1 is symmetric)
        S = A @ H_inv_At           # A H^-1 A^T
        # the working set as an index array (numpy indexes with an array far quicker than
        # with a list); W = work[:count]
        work = self._work
        count = 0
        if start is not None:
            for row in start:          # a few rows: scalar writes beat array operations
                if 0 <= row < rows:
                    work[count] = row
                    count += 1
        settle = count > 0        # the start set's multipliers first, then the usual iteration
        x, r = x_free, r0         # the point and its residual A x - b (r0 is only read)
        lam = _NONE
        lam0 = 0.0                # the multiplier while one row works (no array)
        self.regularised = regularised = False
        for iteration in range(self.max_iterations):
            if not settle:
                # the working rows' residual (met to eps lam at most), then left out of the search
                worst_working = 0.0
                if count == 1:
                    w0 = int(work[0])
                    worst_working = float(r[w0])
                    r[w0] = -np.inf
                elif count:
                    W = work[:count]
                    worst_working = float(r.take(W).max())
                    r[W] = -np.inf
                j = int(r.argmax())
                if not r[j] > FEASIBLE_TOL:
                    # the KKT check: every other row met (NaN fails), the working ones to eps lam
                    if not (r[j] <= FEASIBLE_TOL and worst_working <= REGULARISED_FEASIBLE_TOL):
                        return None
                    self.iterations = iteration
                    self.regularised = regularised
                    self.working = work[:count].tolist()
                    return x.copy() if x is x_free else x
                work[count] = j
                count += 1
            settle = False
            while True:
                if count == 1:
                    w0 = int(work[0])
                    s = float(S[w0, w0])
                    if not s > 0.0:
                        return None
                    lam0 = float(r0[w0]) / s
                    if not lam0 < MULTIPLIER_TOL:      # NaN stays, and fails the check
                        break
                    count = 0
                    break
                W = work[:count]
                residual = r0.take(W)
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
            if count == 1:           # the common case: one row of A H^-1, no gather
                x = x_free - lam0 * AH_inv[int(work[0])]
            elif count:
                x = x_free - lam @ AH_inv.take(work[:count], 0)
            else:
                x, r = x_free, r0
                continue
            r = A @ x
            r -= b
        return None
