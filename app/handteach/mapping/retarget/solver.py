"""The retargeting QP, built from tasks and limits and solved each step: exactly when no
constraint binds (one Cholesky solve) or a few do (the active set on the same factor), else
by PIQP (dense); while an object is held, by PIQP with a slack on the grasp rows.

    min_dq  1/2 dq^T H dq + c^T dq     (sum of the tasks' pieces + singularity damping)
    s.t.    lower <= dq <= upper        (position with margin + braking, velocity, acceleration)
            G dq <= h                   (collision dampers, when a CollisionLimit is given;
                                         grasp-wrench rows, while an object is held)

The solver keeps the command stream's own state (q, v): every step it outputs lies within
the joint limits, and differs from the last by at most the velocity and acceleration
limits; targets with NaN/inf are refused before they reach any task.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import piqp
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv, dpotrf

from handteach.mapping.retarget.active_set import ActiveSetStep
from handteach.mapping.retarget.collision_limit import CollisionLimit
from handteach.mapping.retarget.grasp_limit import GraspWrenchLimit
from handteach.mapping.retarget.joint_limits import FusedJointLimits
from handteach.mapping.retarget.limit import Limit
from handteach.mapping.retarget.pose_rows import FramePitchRows, FramePoseRows
from handteach.mapping.retarget.posture_task import PostureTask
from handteach.mapping.retarget.smoothness_task import SmoothnessTask
from handteach.mapping.retarget.state import KinematicState
from handteach.mapping.retarget.task import Task
from handteach.robot.kinematics import RobotModel

FloatArray = NDArray[np.float64]
RowFill = Callable[[KinematicState, FloatArray, FloatArray], None]   # writes a block's WJ and W r

# cost of the grasp rows' slack (linear and quadratic): a margin fraction of 0.01 weighs
# more than any tracking error the QP could gain by giving it up
SLACK_PRICE = 1e3


@dataclass(frozen=True)
class SingularityDamping:
    """Extra damping as the primary tasks' Jacobian loses rank (Nakamura & Hanafusa).

    With sigma the smallest singular value of the stacked, weighted primary Jacobian,
    ``lambda = max_damping (1 - (sigma / threshold)^2)`` below ``threshold``: the arm slows
    down along the lost direction instead of jumping.
    """

    threshold: float = 0.04
    max_damping: float = 0.02


@dataclass(slots=True)
class StepResult:
    q_rad: FloatArray             # the next command
    dq_rad: FloatArray            # the step taken
    solved: bool                  # False: PIQP failed, the arm brakes as hard as allowed
    damping: float                # singularity damping used


def _gram_sigma2(gram: FloatArray) -> float:
    """det(gram)^(1/m) of a symmetric positive semi-definite m x m gram matrix, from its
    Cholesky factor (one LAPACK call: a fifth of np.linalg.det's cost at this size); 0 when
    the factorisation fails (the gram is singular to working precision)."""
    L, info = dpotrf(gram)
    if info != 0:
        return 0.0
    prod = math.prod(L.diagonal().tolist())
    return prod ** (2.0 / gram.shape[0]) if prod > 0.0 else 0.0


class RetargetSolver:
    """One QP per control period; see the module docstring."""

    def __init__(
        self,
        robot: RobotModel,
        tasks: Sequence[Task],
        limits: Sequence[Limit],
        collision: CollisionLimit | None = None,
        primary_tasks: Sequence[Task] = (),
        singularity: SingularityDamping | None = None,
        dt_s: float = 1.0 / 30.0,
        task_rate_per_s: float | None = None,
    ) -> None:
        self.robot = robot
        self.state = KinematicState(robot)
        self.tasks = list(tasks)
        self.limits = list(limits)
        self.collision = collision
        self.primary_tasks = list(primary_tasks)
        self.singularity = singularity or SingularityDamping()
        self.dt_s = float(dt_s)
        # Task gains as a rate: each step removes the fraction min(1, rate dt) of the error.
        # A greedy full step (gain 1) asks for more than the acceleration limit gives and
        # then overshoots; a rate below a_max / v_max brakes within the limits (no ringing).
        self.task_rate_per_s = task_rate_per_s
        n = robot.dof
        self.n = n
        self.H = np.zeros((n, n), order="F")
        self.c = np.zeros(n)
        # every constraint as rows a dq <= b, [I; -I; G] against [upper; -lower; h] (the active
        # set's form): with collision rows the exact step tests them all in one product, and
        # the active set starts from that product. The step box [upper; -lower] is b's head,
        # one 2 x n array: without rows the exact step reads both sides in one comparison.
        spare = 0 if collision is None else collision.max_rows
        self._rows_A = np.zeros((2 * n + spare, n))
        self._rows_A[:n] = np.eye(n)
        self._rows_A[n: 2 * n] = -np.eye(n)
        self._rows_b = np.zeros(2 * n + spare)
        if collision is not None:
            collision.write_rows_into(self._rows_A[2 * n:], self._rows_b[2 * n:])
        self._caps = self._rows_b[: 2 * n].reshape(2, n)
        self.upper = self._caps[0]
        self._negated_lower = self._caps[1]
        self.lower = np.zeros(n)
        self._minus_plus = np.array([[-1.0], [1.0]])
        self._signed_step = np.zeros((2, n))
        self._q_lower = robot.profile.lower_rad
        self._q_upper = robot.profile.upper_rad
        self.q_rad = np.asarray(robot.profile.clip(robot.profile.home_rad), dtype=float)
        self.v_rad_s = np.zeros(n)
        self._solver = piqp.DenseSolver()
        self._solver.settings.verbose = False
        self._solver.settings.compute_timings = False
        self._solver.settings.eps_abs = 1e-7
        self._solver.settings.eps_rel = 1e-7
        self._set_up = False
        self._rows = -1                        # general rows PIQP was set up with
        self.grasp: GraspWrenchLimit | None = None   # set while an object is held
        self.grasp_margin: float | None = None        # the GWS margin of the last step
        # the QP with a slack on the grasp rows: its own PIQP problem, one variable larger
        self._slack_solver = piqp.DenseSolver()
        self._slack_set_up = False
        self._slack_rows = -1
        self._H_slack: FloatArray | None = None
        self._G_slack = np.zeros((0, 0))
        self._c_slack = np.zeros(0)
        self._smoothness = [t for t in self.tasks if isinstance(t, SmoothnessTask)]
        # the exact step's Cholesky factor and H^-1 c, for the active set when it declines
        self._factor: FloatArray | None = None
        self._H_inv_c = np.zeros(n)
        self._x_free = np.zeros(n)                      # -H^-1 c
        self._residual: FloatArray | None = None        # A x_free - b with collision rows
        self._active_set = ActiveSetStep(n, 0 if collision is None else collision.max_rows)
        self._last_binding: list[int] = []    # the active set's last binding rows (see _constrained_step)
        self._prepare_rows()
        self._fused = FusedJointLimits.from_limits(self.limits)

    def reset(self, q_rad: FloatArray, v_rad_s: FloatArray | None = None) -> None:
        q = np.asarray(q_rad, dtype=float).reshape(-1)
        if q.size != self.n or not np.all(np.isfinite(q)):
            raise ValueError(f"reset needs {self.n} finite joint values")
        self.q_rad = self.robot.profile.clip(q)
        self.v_rad_s = np.zeros(self.n) if v_rad_s is None else np.asarray(v_rad_s, dtype=float).copy()
        self._last_binding = []       # a new state: the last binding set says nothing about it

    # -- QP assembly ------------------------------------------------------------------------
    def _prepare_rows(self) -> None:
        """Preallocate the stacked weighted Jacobian: one row block per non-identity task."""
        n = self.n
        self._row_tasks = [t for t in self.tasks if not t.identity_jacobian]
        self._diag_tasks = [t for t in self.tasks if t.identity_jacobian]
        dims = [t.dim or n for t in self._row_tasks]
        m = int(sum(dims))
        # With a task rate, posture and smoothness (scalar costs) join A as rows w I below the
        # pose rows: their H and c terms then come out of the same two products
        stackable = self.task_rate_per_s is not None and all(
            type(t) in (PostureTask, SmoothnessTask) and t.cost.size == 1 for t in self._diag_tasks)
        stacked = self._diag_tasks if stackable else []
        self._A_all = np.zeros((m + n * len(stacked), n))
        self._b_all = np.zeros(m + n * len(stacked))
        self.A = self._A_all[:m]      # the row tasks' part (all of it without stacked rows)
        self.b = self._b_all[:m]
        self._stacked_rows: list[tuple[Task, FloatArray, float]] = []
        for k, task in enumerate(stacked):
            block = slice(m + k * n, m + (k + 1) * n)
            w = float(task.cost[0])
            self._A_all[block] = w * np.eye(n)
            self._stacked_rows.append((task, self._b_all[block], task.gain * w))
        self._blocks: list[tuple[Task, FloatArray, FloatArray, float, float]] = []
        self._row_gain = np.ones(m)
        primary = {id(t) for t in self.primary_tasks}
        primary_rows: list[int] = []
        start = 0
        for task, dim in zip(self._row_tasks, dims, strict=True):
            sl = slice(start, start + dim)
            self._blocks.append((task, self.A[sl], self.b[sl], task.gain, task.lm_damping))
            self._row_gain[sl] = task.gain
            if id(task) in primary:
                primary_rows.extend(range(start, start + dim))
            start += dim
        self._fills = self._merged_fills()
        rows = len(primary_rows)
        self._J_primary: FloatArray | None = None       # a view of A's primary rows, if contiguous
        if rows and primary_rows == list(range(primary_rows[0], primary_rows[0] + rows)):
            self._J_primary = self.A[primary_rows[0]: primary_rows[0] + rows]
        self._gram = np.zeros((min(rows, n), min(rows, n)))
        self._primary_rows = np.array(primary_rows, dtype=int)
        self._has_primary = rows > 0
        self._gram_of_rows = rows <= n         # J J^T (rows x rows), else J^T J (n x n)
        self._Ab = np.zeros(m)
        self._H_diag = np.einsum("ii->i", self.H)   # a writable view of H's diagonal
        self._diag_w2 = 0.0 if stacked else float(sum(float(t.cost[0]) ** 2 for t in self._diag_tasks))
        # identity-Jacobian tasks keep their own gain (the rate applies to the pose tasks)
        self._diag_gain_w2 = [(t, t.gain * float(t.cost[0]) ** 2) for t in self._diag_tasks]
        # one Levenberg-Marquardt weight for every row task (the default problem): mu from
        # one dot product over all rows instead of one per task
        lms = {lm for _t, _J, _r, _g, lm in self._blocks}
        self._uniform_lm = lms.pop() if len(lms) == 1 else None
        smooths = [t for t in self._diag_tasks if isinstance(t, SmoothnessTask)]
        self._smooth_fast = smooths[0] if len(smooths) == 1 else None

    def _merged_fills(self) -> list[tuple[RowFill, FloatArray, FloatArray]]:
        """Each row block's fill, with a frame's position and orientation (or pitch) blocks merged
        into one."""
        fills: list[tuple[RowFill, FloatArray, FloatArray]] = []
        k = 0
        rows = 0
        while k < len(self._blocks):
            task, WJ, Wr = self._blocks[k][:3]
            nxt = self._blocks[k + 1][0] if k + 1 < len(self._blocks) else None
            merged = next((m for m in (FramePoseRows, FramePitchRows) if nxt is not None and m.pairs(task, nxt)),
                          None)
            if merged is not None:
                rows_filled = merged(task, nxt)   # type: ignore[arg-type]
                dim = rows_filled.rows
                fills.append((rows_filled.fill, self.A[rows: rows + dim], self.b[rows: rows + dim]))
                rows += dim
                k += 2
                continue
            fills.append((task.fill, WJ, Wr))
            rows += WJ.shape[0]
            k += 1
        return fills

    def _singularity_damping(self) -> float:
        if not self._has_primary:
            return 0.0
        J = self._J_primary if self._J_primary is not None else self.A[self._primary_rows]
        # geometric mean of the squared singular values, det(J J^T)^(1/m): zero exactly at
        # a singularity, cheap (one Cholesky factor) and in the units of sigma^2
        gram = self._gram
        if self._gram_of_rows:
            np.matmul(J, J.T, out=gram)
        else:
            np.matmul(J.T, J, out=gram)
        sigma2 = _gram_sigma2(gram)
        s = self.singularity
        ratio = sigma2 / (s.threshold * s.threshold)
        return s.max_damping * (1.0 - ratio) if ratio < 1.0 else 0.0

    def build(self, dt_s: float, mend_box: bool = True) -> tuple[float, FloatArray | None, FloatArray | None]:
        """Fill H, c and the step box from the current state; returns (damping, G, h).

        ``mend_box=False`` leaves an empty box (lower > upper somewhere) as it is: ``step``
        mends it only when the exact step declines, which it does for an empty box.
        """
        state = self.state
        state.update(self.q_rad, copy=False)    # q_rad is replaced each step, never changed
        for t in self._smoothness:
            t.dq_prev_rad = self.v_rad_s * dt_s       # for anyone reading the task's residual
        H, c = self.H, self.c
        mu = 1e-9
        uniform_lm = self._uniform_lm
        if uniform_lm is None:
            for task, WJ, Wr, _gain, lm in self._blocks:
                task.fill(state, WJ, Wr)
                if lm > 0.0:
                    mu += lm * float(Wr @ Wr)
        else:
            for fill, WJ, Wr in self._fills:
                fill(state, WJ, Wr)
        if uniform_lm:
            mu += uniform_lm * float(self.b @ self.b)
        rate = self.task_rate_per_s
        if self._stacked_rows:
            assert rate is not None
            g = min(1.0, rate * dt_s)
            # rows scaled by 1/g: the product below is scaled by g, these tasks keep their gain
            for task, b_rows, gain_w in self._stacked_rows:
                if type(task) is SmoothnessTask:
                    np.multiply(self.v_rad_s, -gain_w * dt_s / g, out=b_rows)     # r = -v dt
                else:
                    np.subtract(self.q_rad, task.q_reference_rad, out=b_rows)   # type: ignore[attr-defined]
                    b_rows *= gain_w / g
            A_all = self._A_all
            np.matmul(A_all.T, A_all, out=H)
            np.matmul(A_all.T, self._b_all, out=c)
            c *= g
            damping = self._singularity_damping()
            self._H_diag += damping + mu
            return self._finish_build(dt_s, damping, mend_box)
        np.matmul(self.A.T, self.A, out=H)
        if rate is None:
            np.multiply(self.b, self._row_gain, out=self._Ab)
            np.matmul(self.A.T, self._Ab, out=c)
        else:
            np.matmul(self.A.T, self.b, out=c)
            c *= min(1.0, rate * dt_s)
        for task, gain_w2 in self._diag_gain_w2:
            if task is self._smooth_fast:
                c -= (gain_w2 * dt_s) * self.v_rad_s     # r = -dq_prev = -v dt
            else:
                c += gain_w2 * task.residual(state)
        damping = self._singularity_damping()
        self._H_diag += self._diag_w2 + (damping + mu)
        return self._finish_build(dt_s, damping, mend_box)

    def _finish_build(self, dt_s: float, damping: float,
                      mend_box: bool) -> tuple[float, FloatArray | None, FloatArray | None]:
        """The step box and the collision rows (the rest of ``build``)."""
        state = self.state
        lower, upper = self.lower, self.upper      # upper: a view of self._caps[0]
        if self._fused is not None:
            self._fused.caps(self.q_rad, self.v_rad_s, dt_s, self._caps)
            np.negative(self._negated_lower, out=lower)
        else:
            lower.fill(-np.inf)
            upper.fill(np.inf)
            for limit in self.limits:
                lo, up = limit.step_bounds(state, self.v_rad_s, dt_s)
                np.maximum(lower, lo, out=lower)
                np.minimum(upper, up, out=upper)
            np.negative(lower, out=self._negated_lower)
        if mend_box:
            self._mend_empty_box()
        G = h = None
        if self.collision is not None:
            G, h = self.collision.compute_qp_inequalities(state, dt_s)
            if G.shape[0] == 0:
                G = h = None
        return damping, G, h

    def _mend_empty_box(self) -> None:
        lower, upper = self.lower, self.upper
        empty = lower > upper
        if empty.any():
            # only from a state this solver did not produce: brake, as the acceleration allows
            mid = np.clip(0.0, lower, upper)
            lower[empty] = upper[empty] = mid[empty]
            np.negative(lower, out=self._negated_lower)
            if self._residual is not None:          # the box moved: the residual with it
                self._residual = self._rows_A @ self._x_free - self._rows_b

    def _unconstrained_step(self, G: FloatArray | None, h: FloatArray | None) -> FloatArray | None:
        """The QP's minimiser when no constraint is active, -H^-1 c, by one Cholesky solve.

        H is positive definite (the damping), so the QP has one minimiser; when this point
        lies in the box and meets every row it is that minimiser (the KKT conditions hold with
        all multipliers zero), exactly rather than to an interior-point tolerance. Most steps
        of a hand's motion bind no limit; None sends the others to the active set.
        """
        factor, x, info = dposv(self.H, self.c)      # x = H^-1 c, the step is -x
        if info != 0:
            self._factor = None
            return None
        self._factor, self._H_inv_c = factor, x
        if self.collision is not None:
            # every row at once, box and clearance (the collision limit writes its rows into
            # the stack; spare rows read 0 <= 1 and always hold); NaN fails the test
            x_free = self._x_free = np.negative(x)
            residual = self._residual = self._rows_A @ x_free
            residual -= self._rows_b
            return x_free if residual.max() <= 0.0 else None
        # [-x; x] <= [upper; -lower], both sides in one comparison; written so that NaN
        # fails it (a comparison with NaN is False)
        signed = self._signed_step
        np.multiply(self._minus_plus, x, out=signed)
        if not (signed <= self._caps).all():
            self._x_free = signed[0]
            return None
        return signed[0]

    def _constrained_step(self, G: FloatArray | None, h: FloatArray | None) -> FloatArray | None:
        """The minimiser by the active set (see :mod:`.active_set`) after the exact step declined:
        the box and the clearance rows filled this step, dependent rows too; None when it does
        not settle (PIQP then solves the step)."""
        if self._factor is None:
            return None
        if self.collision is not None and self._residual is not None:
            # the exact step's stacked rows and residual (spare rows never bind)
            pairs = self.collision.row_pairs
            x = self._active_set.solve_rows(self._factor, self._x_free, self._rows_A, self._rows_b,
                                            self._residual, self._start_rows(pairs))
        else:
            pairs = []
            x = self._active_set.solve(self._factor, self._x_free, self.lower, self.upper, None, None,
                                       self._start_rows(pairs))
        # the binding set for the next step: box rows by index, clearance rows by their pair
        # (rows are ordered by distance and change places from step to step)
        box = 2 * self.n
        self._last_binding = [] if x is None else [
            i if i < box else -1 - pairs[i - box] for i in self._active_set.working]
        return x

    def _start_rows(self, pairs: list[int]) -> list[int]:
        """The last step's binding set as this step's rows (its clearance pairs still filled)."""
        box = 2 * self.n
        rows: list[int] = []
        for key in self._last_binding:
            if key >= 0:
                rows.append(key)                 # a box row
            elif -1 - key in pairs:              # a clearance pair, filled again this step
                rows.append(box + pairs.index(-1 - key))
        return rows

    def _solve_qp(self, G: FloatArray | None, h: FloatArray | None) -> FloatArray | None:
        s = self._solver
        rows = 0 if G is None else G.shape[0]
        if rows != self._rows:
            self._set_up = False               # the QP changed size (an object taken or let go)
            self._rows = rows
        if not self._set_up:
            if G is None:
                s.setup(self.H, self.c, x_l=self.lower, x_u=self.upper)
            else:
                s.setup(self.H, self.c, G=np.asfortranarray(G), h_u=h, x_l=self.lower, x_u=self.upper)
            self._set_up = True
        elif G is None:
            s.update(P=self.H, c=self.c, x_l=self.lower, x_u=self.upper)
        else:
            s.update(P=self.H, c=self.c, G=G, h_u=h, x_l=self.lower, x_u=self.upper)
        status = s.solve()
        if status != piqp.PIQP_SOLVED:
            return None
        x = np.array(s.result.x)     # a copy: PIQP's own is read-only
        return x if np.isfinite(x).all() else None

    # -- one step -----------------------------------------------------------------------------
    def step(self, dt_s: float | None = None) -> StepResult:
        """Solve one period towards the tasks' current targets and advance the command state."""
        dt = self.dt_s if dt_s is None else float(dt_s)
        if not math.isfinite(dt) or dt <= 0:
            raise ValueError("dt must be a positive number of seconds")
        damping, G, h = self.build(dt, mend_box=False)
        solved = True
        # while an object is held the grasp rows may bind: their slack needs PIQP
        dq = self._unconstrained_step(G, h) if self.grasp is None else None
        if dq is not None:
            self._last_binding = []        # nothing bound: the next binding set starts afresh
        else:
            self._mend_empty_box()
            if self.grasp is None:
                dq = self._constrained_step(G, h)
                if dq is None:
                    dq = self._solve_qp(G, h)
            else:
                dq = self._solve_with_grasp(G, h, dt)
            solved = dq is not None
            if dq is None:
                dq = np.clip(np.zeros(self.n), self.lower, self.upper)
            # PIQP meets bounds to its tolerance; the command meets them exactly
            np.maximum(dq, self.lower, out=dq)
            np.minimum(dq, self.upper, out=dq)
        q_next = self.q_rad + dq
        # the hard limits hold whatever happened above (an empty step box from a state this
        # solver did not produce settles on one of its sides, which may lie past a limit)
        np.maximum(q_next, self._q_lower, out=q_next)     # in place: this runs every step
        np.minimum(q_next, self._q_upper, out=q_next)
        dq = q_next - self.q_rad
        if self.grasp is not None:
            self.grasp_margin = self.grasp.margin_of(self.state, self.v_rad_s, dq, dt)
        self.q_rad = q_next
        self.v_rad_s = dq * (1.0 / dt)
        return StepResult(q_next.copy(), dq, solved, damping)

    def _solve_with_grasp(self, G: FloatArray | None, h: FloatArray | None, dt: float) -> FloatArray | None:
        """Solve with the grasp rows nearest to binding and one slack on them; if the solution
        breaks a facet left out, solve again with the rows nearest to binding there (3 tries)."""
        grasp = self.grasp
        assert grasp is not None
        n = self.n
        G_all, h_all = grasp.all_rows(self.state, self.v_rad_s, dt)
        probes: list[FloatArray] = [self.v_rad_s * dt]
        collision_rows = 0 if G is None else G.shape[0]
        rows_total = collision_rows + grasp.max_rows
        H = self._H_slack
        if H is None or self._slack_rows != rows_total:
            self._slack_solver = piqp.DenseSolver()
            self._slack_solver.settings.verbose = False
            self._slack_solver.settings.compute_timings = False
            self._slack_set_up = False
            self._slack_rows = rows_total
            H = self._H_slack = np.zeros((n + 1, n + 1))
            self._G_slack = np.zeros((rows_total, n + 1), order="F")
            self._G_slack[collision_rows:, n] = -1.0
            self._c_slack = np.zeros(n + 1)
            self._c_slack[n] = SLACK_PRICE
            H[n, n] = SLACK_PRICE
        H[:n, :n] = self.H
        self._c_slack[:n] = self.c
        G_aug, c_aug = self._G_slack, self._c_slack
        x_l = np.append(self.lower, 0.0)
        x_u = np.append(self.upper, np.inf)
        if G is not None:
            G_aug[:collision_rows, :n] = G
        dq: FloatArray | None = None
        solver = self._slack_solver
        for _attempt in range(3):
            rows = grasp.select_rows(G_all, h_all, probes)
            G_aug[collision_rows:, :n] = G_all[rows]
            h_aug = h_all[rows] if h is None else np.concatenate([h, h_all[rows]])
            if not self._slack_set_up:
                solver.setup(H, c_aug, G=G_aug, h_u=h_aug, x_l=x_l, x_u=x_u)
                self._slack_set_up = True
            else:
                solver.update(P=H, c=c_aug, G=G_aug, h_u=h_aug, x_l=x_l, x_u=x_u)
            if solver.solve() != piqp.PIQP_SOLVED:
                return None
            x = np.array(solver.result.x)
            if not np.isfinite(x).all():
                return None
            dq, slack = x[:n], max(float(x[n]), 0.0)
            if float(np.max(G_all @ dq - h_all)) <= slack + 1e-6:
                break
            probes.append(dq)
        return dq
