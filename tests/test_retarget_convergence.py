"""The retargeting QP reaches reachable targets (1 mm / 1 deg) on both arms, and every task's
Jacobian (and the collision rows') agrees with finite differences on the real URDFs."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from handteach.mapping.retarget import (
    CollisionLimit,
    FrameOrientationTask,
    FramePositionTask,
    PostureTask,
    RetargetConfig,
    Retargeter,
    SmoothnessTask,
    ToolPitchTask,
)
from handteach.mapping.retarget.pitch_task import pitch_of
from handteach.mapping.retarget.state import KinematicState
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene

ROBOTS = ["px100", "panda"]


def _random_q(profile, rng: np.random.Generator, shrink: float = 0.8) -> np.ndarray:
    mid = 0.5 * (profile.lower_rad + profile.upper_rad)
    half = 0.5 * (profile.upper_rad - profile.lower_rad) * shrink
    return rng.uniform(mid - half, mid + half)


def _fd_jacobian(task, state: KinematicState, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(q.size):
        dq = np.zeros(q.size)
        dq[i] = eps
        state.update(q + dq)
        plus = task.residual(state)
        state.update(q - dq)
        minus = task.residual(state)
        cols.append((plus - minus) / (2 * eps))
    state.update(q)
    return np.column_stack(cols)


@pytest.mark.parametrize("robot", ROBOTS)
def test_task_jacobians_match_finite_differences(robot: str) -> None:
    profile = load_profile(robot)
    model = RobotModel(profile)
    state = KinematicState(model)
    rng = np.random.default_rng(11)
    position = FramePositionTask(profile.ee_frame)
    orientation = FrameOrientationTask(profile.ee_frame)
    pitch = ToolPitchTask(profile.ee_frame, approach_axis=0 if robot == "px100" else 2)
    posture = PostureTask(profile.home_rad)
    checked = 0
    for _ in range(20):
        q = _random_q(profile, rng)
        T_goal = model.frame_pose(_random_q(profile, rng))
        position.set_target(T_goal[:3, 3])
        orientation.set_target(T_goal[:3, :3])
        state.update(q)
        R = state.frame_rotation(state.frame_id(profile.ee_frame))
        if abs(pitch_of(R, pitch.approach_axis)) > 1.4:
            continue  # the pitch is not differentiable pointing straight up/down
        if np.linalg.norm(orientation.residual(state)) > 3.0:
            continue  # log3 is not differentiable at a half turn
        pitch.set_target(0.3)
        for task in (position, orientation, pitch, posture):
            J = task.jacobian(state)
            J_fd = _fd_jacobian(task, state, q)
            np.testing.assert_allclose(J, J_fd, atol=1e-5, err_msg=type(task).__name__)
        checked += 1
    assert checked >= 10


def test_smoothness_objective_is_the_velocity_change() -> None:
    profile = load_profile("panda")
    state = KinematicState(RobotModel(profile))
    state.update(profile.home_rad)
    task = SmoothnessTask(cost=0.5)
    task.dq_prev_rad = np.linspace(-0.01, 0.02, profile.dof)
    H, c = task.compute_qp_objective(state)
    rng = np.random.default_rng(0)
    for _ in range(5):
        dq = rng.normal(size=profile.dof) * 0.01
        # 1/2 dq^T H dq + c^T dq equals |w (dq - dq_prev)|^2 / 2 up to a constant
        value = 0.5 * dq @ H @ dq + c @ dq
        expected = 0.5 * 0.25 * np.sum((dq - task.dq_prev_rad) ** 2) - 0.5 * 0.25 * np.sum(task.dq_prev_rad ** 2)
        assert value == pytest.approx(expected, abs=1e-12)


def test_collision_rows_predict_the_change_of_distance() -> None:
    """Each damper row is the distance's gradient: row . dq matches d(q + dq) - d(q)."""
    profile = load_profile("px100")
    model = RobotModel(profile)
    collision = CollisionLimit(model, load_scene("seed_b"), influence_m=1.0, max_rows=64)
    state = KinematicState(model)
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(30):
        q = _random_q(profile, rng, 0.6)
        state.update(q)
        G, h = collision.compute_qp_inequalities(state, 1 / 30)
        d0 = collision.distances_m.copy()
        if np.min(d0) < 0.005:
            continue  # penetrating or touching: the distance is not smooth there
        dq = rng.normal(size=profile.dof) * 3e-4
        state.update(q + dq)
        d1 = collision._compute_distances(state)
        assert collision.row_pairs
        for row, pair in enumerate(collision.row_pairs):
            predicted = -G[row] @ dq
            assert predicted == pytest.approx(d1[pair] - d0[pair], abs=2e-6 + 0.03 * abs(d1[pair] - d0[pair]))
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize("robot", ROBOTS)
def test_reaches_reachable_targets_within_1mm_and_1deg(robot: str) -> None:
    profile = load_profile(robot)
    model = RobotModel(profile)
    retargeter = Retargeter(model, None, RetargetConfig(collision=False))
    rng = np.random.default_rng(3 if robot == "px100" else 8)
    for _ in range(8):
        retargeter.reset(profile.home_rad)
        q_goal = np.clip(profile.home_rad + rng.uniform(-0.6, 0.6, profile.dof),
                         profile.lower_rad + 0.05, profile.upper_rad - 0.05)
        T_goal = model.frame_pose(q_goal)
        retargeter.set_target(T_goal)
        for _ in range(300):
            retargeter.step()
        T = model.frame_pose(retargeter.q_rad)
        assert np.linalg.norm(T[:3, 3] - T_goal[:3, 3]) < 1e-3
        if robot == "panda":
            angle = np.linalg.norm(pin.log3(T[:3, :3] @ T_goal[:3, :3].T))
        else:
            angle = abs(pitch_of(T[:3, :3]) - pitch_of(T_goal[:3, :3]))
        assert np.degrees(angle) < 1.0


@pytest.mark.parametrize("robot", ROBOTS)
def test_fast_path_rows_equal_the_tasks_definitions(robot: str) -> None:
    """The solver's fill() writes cost * J and cost * r, the same as jacobian()/residual()."""
    profile = load_profile(robot)
    model = RobotModel(profile)
    state = KinematicState(model)
    rng = np.random.default_rng(21)
    tasks = [FramePositionTask(profile.ee_frame, 0.7), FrameOrientationTask(profile.ee_frame, 0.3),
             ToolPitchTask(profile.ee_frame, approach_axis=0 if robot == "px100" else 2, cost=0.4)]
    for _ in range(10):
        q = _random_q(profile, rng)
        T_goal = model.frame_pose(_random_q(profile, rng))
        tasks[0].set_target(T_goal[:3, 3])
        tasks[1].set_target(T_goal[:3, :3])
        tasks[2].set_target(0.2)
        state.update(q)
        for task in tasks:
            WJ = np.zeros((task.dim, profile.dof))
            Wr = np.zeros(task.dim)
            task.fill(state, WJ, Wr)
            np.testing.assert_allclose(WJ, task.cost[0] * task.jacobian(state), atol=1e-12)
            np.testing.assert_allclose(Wr, task.cost[0] * task.residual(state), atol=1e-12)


def test_retarget_bench_section_reports_its_keys(shared_data, monkeypatch: pytest.MonkeyPatch) -> None:
    """The ``retarget`` bench section runs on the reference data (a short stream) and reports
    every key; speed is not asserted here, only that both solvers tracked the same stream."""
    import argparse

    from handteach.bench import retarget as bench

    monkeypatch.setenv("HANDTEACH_SHARED_DATA", str(shared_data))
    monkeypatch.setattr(bench, "QUICK_FRAMES", 30)
    result = bench.run(argparse.Namespace(quick=True))
    for key in ("ours_us_p50", "ours_us_p99", "pink_us_p50", "speedup", "ours_err_mm", "pink_err_mm",
                "collision_us_p99", "ours_cpu_us_p50", "ours_cpu_us_p99", "pink_cpu_us_p50", "speedup_cpu",
                "collision_cpu_us_p99"):
        assert np.isfinite(result[key]) and result[key] > 0, key
    # a thread's CPU time is part of the wall time it spans
    assert result["ours_cpu_us_p50"] <= result["ours_us_p50"] * 1.01 + 1.0
    assert result["video_frames_with_wrist"] > 20
    assert set(result["per_robot"]) == {"px100", "panda"}
    # the same formulation: both track the stream to within a few millimetres of each other
    assert abs(result["ours_err_mm"] - result["pink_err_mm"]) < 0.2 * result["pink_err_mm"]
    assert "speedup" in bench.table(result) and "thread CPU time" in bench.table(result)
