"""The solver's exact step (one Cholesky solve when no constraint binds) against PIQP on the
same QPs, and the Cholesky singularity measure against the determinant."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.mapping.retarget import RetargetConfig, Retargeter
from handteach.mapping.retarget.solver import _gram_sigma2
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene

DT_S = 1.0 / 30.0


def _objective(solver, x: np.ndarray) -> float:
    return float(0.5 * x @ solver.H @ x + solver.c @ x)


@pytest.mark.parametrize(("robot", "collision"), [("px100", True), ("panda", False), ("panda", True)])
def test_exact_step_is_the_qp_minimiser_or_declines(robot: str, collision: bool) -> None:
    """Random targets around the workspace: whenever the exact step is taken it meets the box
    and every collision row and its cost is no worse than PIQP's; when it declines, PIQP's
    way is needed (the unconstrained minimiser really breaks a constraint)."""
    profile = load_profile(robot)
    model = RobotModel(profile)
    scene = load_scene("seed_b") if collision else None
    retargeter = Retargeter(model, scene, RetargetConfig(collision=collision, dt_s=DT_S))
    retargeter.reset(profile.home_rad)
    solver = retargeter.solver
    rng = np.random.default_rng(15)
    T_home = model.frame_pose(profile.home_rad)
    taken = declined = 0
    T = T_home.copy()
    for step in range(240):
        if step % 20 == 0:     # a new random target every 20 steps: moves that hit the limits
            T = T_home.copy()
            T[:3, 3] += rng.uniform(-0.25, 0.25, 3) * (0.5 if robot == "px100" else 1.0)
        retargeter.set_target(T)
        _, G, h = solver.build(DT_S)
        exact = solver._unconstrained_step(G, h)
        reference = solver._solve_qp(G, h)
        assert reference is not None
        if exact is not None:
            taken += 1
            assert np.all(exact >= solver.lower) and np.all(exact <= solver.upper)
            if G is not None:
                assert np.all(G @ exact <= h)
            assert _objective(solver, exact) <= _objective(solver, reference) + 1e-12
            np.testing.assert_allclose(exact, reference, atol=2e-3)
        else:
            declined += 1
            free = np.linalg.solve(solver.H, -solver.c)
            slack = np.concatenate([free - solver.lower, solver.upper - free,
                                    [] if G is None else h - G @ free])
            assert slack.min() < 0.0
        retargeter.step(DT_S)
        assert np.all(solver.q_rad >= profile.lower_rad) and np.all(solver.q_rad <= profile.upper_rad)
    assert taken > 0 and declined > 0     # both branches ran


def test_exact_step_declines_a_non_finite_solution() -> None:
    profile = load_profile("panda")
    retargeter = Retargeter(RobotModel(profile), None, RetargetConfig(collision=False))
    solver = retargeter.solver
    solver.build(DT_S)
    solver.c[2] = np.nan
    assert solver._unconstrained_step(None, None) is None


def test_gram_measure_equals_the_determinant_root() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        m = int(rng.integers(1, 7))
        J = rng.normal(size=(m, 7)) * rng.uniform(0.01, 2.0)
        gram = J @ J.T
        expected = np.linalg.det(gram) ** (1.0 / m)
        assert _gram_sigma2(gram) == pytest.approx(expected, rel=1e-9)
    # rank-deficient: the measure is zero to rounding (the cube root of a rounding error),
    # far below the damping threshold's 0.04^2 = 1.6e-3: full singularity damping
    J = rng.normal(size=(3, 7))
    J[2] = J[0] + J[1]
    assert _gram_sigma2(J @ J.T) < 1e-4
    assert _gram_sigma2(np.zeros((6, 6))) == 0.0


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_built_qp_equals_the_sum_of_the_tasks_pieces(robot: str) -> None:
    """H and c as the solver assembles them (merged pose rows, posture and smoothness as
    stacked rows) against each task's own (H, c), at random states and targets."""
    profile = load_profile(robot)
    model = RobotModel(profile)
    retargeter = Retargeter(model, None, RetargetConfig(collision=False, dt_s=DT_S))
    solver = retargeter.solver
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(profile.lower_rad, profile.upper_rad)
        solver.reset(q, rng.uniform(-0.5, 0.5, profile.dof) * profile.velocity_rad_s)
        T = model.frame_pose(rng.uniform(profile.lower_rad, profile.upper_rad))
        retargeter.set_target(T)
        dt = float(rng.uniform(0.01, 0.05))
        damping, _, _ = solver.build(dt)
        state = solver.state
        g = min(1.0, float(solver.task_rate_per_s) * dt)
        H = np.eye(profile.dof) * (damping + 1e-9)
        c = np.zeros(profile.dof)
        for task in solver.tasks:
            H_task, c_task = task.compute_qp_objective(state)
            H += H_task
            c += c_task if task.identity_jacobian else g * c_task
        np.testing.assert_allclose(solver.H, H, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(solver.c, c, rtol=1e-10, atol=1e-12)


def _tool_vertical_q(model: RobotModel, rng: np.random.Generator) -> np.ndarray | None:
    """A PX100 pose with the tool (x axis) pointing straight down or up: the wrist angle where
    the axis' horizontal part along the arm's plane changes sign, by bisection (|a_xy| ~ 1e-16)."""
    profile = model.profile
    q = rng.uniform(profile.lower_rad, profile.upper_rad)

    def along(wrist: float) -> float:
        q[3] = wrist
        a = model.frame_pose(q)[:3, 0]
        return float(a[0] * np.cos(q[0]) + a[1] * np.sin(q[0]))

    grid = np.linspace(profile.lower_rad[3], profile.upper_rad[3], 25)
    values = [along(w) for w in grid]
    for lo, hi, f_lo, f_hi in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True):
        if f_lo * f_hi < 0:
            for _ in range(80):
                mid = 0.5 * (lo + hi)
                if (along(mid) < 0) == (f_lo < 0):
                    lo = mid
                else:
                    hi = mid
            q[3] = lo
            return q
    return None


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_merged_frame_rows_equal_the_tasks_own_fills(robot: str) -> None:
    """Position + pitch and position + orientation rows written together equal the tasks'
    own rows, on random poses and targets, the PX100's also with the tool pointing straight
    down or up (where the pitch axis falls back to the tool's next axis)."""
    from handteach.mapping.retarget import FrameOrientationTask, FramePositionTask, ToolPitchTask
    from handteach.mapping.retarget.pose_rows import FramePitchRows, FramePoseRows
    from handteach.mapping.retarget.state import KinematicState

    profile = load_profile(robot)
    model = RobotModel(profile)
    state = KinematicState(model)
    ee = profile.ee_frame
    axis = 0 if robot == "px100" else 2
    rng = np.random.default_rng(33)
    position = FramePositionTask(ee, float(rng.uniform(0.2, 2.0)))
    pitch = ToolPitchTask(ee, approach_axis=axis, cost=float(rng.uniform(0.05, 1.0)))
    orientation = FrameOrientationTask(ee, float(rng.uniform(0.05, 1.0)))
    merged = [(FramePitchRows(position, pitch), [position, pitch]),
              (FramePoseRows(position, orientation), [position, orientation])]
    assert FramePitchRows.pairs(position, pitch) and not FramePitchRows.pairs(pitch, position)
    fid = state.frame_id(ee)
    degenerate = 0
    for trial in range(300):
        q = _tool_vertical_q(model, rng) if robot == "px100" and trial % 10 == 0 else None
        state.update(rng.uniform(profile.lower_rad, profile.upper_rad) if q is None else q)
        if q is not None:
            a = state.frame_rotation(fid)[:, axis]
            degenerate += bool(np.hypot(a[0], a[1]) <= 1e-9)
        T_goal = model.frame_pose(rng.uniform(profile.lower_rad, profile.upper_rad))
        position.set_target(T_goal[:3, 3])
        orientation.set_target(T_goal[:3, :3])
        pitch.set_target(float(rng.uniform(-1.5, 1.5)))
        for rows, tasks in merged:
            m = sum(t.dim for t in tasks)
            WJ, Wr = np.full((m, profile.dof), np.nan), np.full(m, np.nan)
            rows.fill(state, WJ, Wr)
            WJ_own, Wr_own = np.zeros((m, profile.dof)), np.zeros(m)
            start = 0
            for task in tasks:
                task.fill(state, WJ_own[start: start + task.dim], Wr_own[start: start + task.dim])
                start += task.dim
            np.testing.assert_allclose(WJ, WJ_own, rtol=1e-14, atol=1e-15)
            np.testing.assert_allclose(Wr, Wr_own, rtol=1e-14, atol=1e-15)
    assert degenerate >= (10 if robot == "px100" else 0)
