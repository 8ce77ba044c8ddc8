"""Figures of a demonstration (path, speed, holds, placement) on demonstrations whose answers
are known by construction; recorded steps with state and object poses round-trip, old ones
still read."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.teach.demo_figures import HOLD_GAP_S, compute_figures, modality_of
from handteach.teach.demonstration import DemoInfo, Demonstration, DemonstrationError, DemoStep, ObjectPose

PROFILE = load_profile("px100")
MODEL = RobotModel(PROFILE)


@pytest.mark.parametrize(("source", "modality"), [("demo", "demo"), ("webcam:0", "camera"), ("webcam:3", "camera"),
                                                  ("/videos/take 1.mp4", "camera"), ("vr", "vr"),
                                                  ("vr:192.168.1.20", "vr"), ("", "camera")])
def test_modality_from_the_recorded_source(source: str, modality: str) -> None:
    assert modality_of(source) == modality


def _info(source: str = "demo") -> DemoInfo:
    return DemoInfo("px100", PROFILE.arm_joints, "test", "2026-01-01T00:00:00+00:00", source=source, scene="seed_b")


@pytest.mark.parametrize("seed", range(5))
def test_waist_sweep_path_speed_and_holds(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q0 = PROFILE.home_rad.copy()
    sweep = rng.uniform(0.3, 1.5) * rng.choice([-1, 1])
    n = int(rng.integers(40, 120))
    dt = rng.uniform(0.02, 0.05, n - 1)
    gaps = rng.choice(n - 1, int(rng.integers(0, 4)), replace=False)
    dt[gaps] = rng.uniform(HOLD_GAP_S + 0.05, 1.0, gaps.size)
    times = np.concatenate([[0.0], np.cumsum(dt)]) + rng.uniform(0, 2)
    demo = Demonstration(_info())
    closed_at = set(rng.choice(n, 3, replace=False).tolist())
    closed = False
    for i, t in enumerate(times):
        q = q0.copy()
        q[0] += sweep * i / (n - 1)
        closed = closed != (i in closed_at)
        demo.append(DemoStep(float(t), q, closed))
    figures = compute_figures("sweep", demo, MODEL)
    radius = float(np.linalg.norm(MODEL.frame_position(q0)[:2]))
    assert figures.path_length_m == pytest.approx(radius * abs(sweep), rel=1e-3)
    assert figures.duration_s == pytest.approx(times[-1] - times[0])
    assert figures.mean_speed_m_s == pytest.approx(figures.path_length_m / figures.duration_s)
    assert figures.holds == gaps.size and figures.hold_time_s == pytest.approx(dt[gaps].sum())
    assert figures.gripper_events == demo.gripper_events
    assert figures.success is None and figures.placement_error_m is None   # no object poses recorded
    assert figures.speed_m_s.shape == figures.time_s.shape and figures.peak_speed_m_s >= figures.mean_speed_m_s * 0.5


@pytest.mark.parametrize("seed", range(6))
def test_placement_error_and_success_from_the_recorded_cube(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = load_scene("seed_b")
    target, cube = scene.target, scene.get("cube")
    assert target is not None
    offset = rng.uniform(-1, 1, 2) * rng.choice([0.005, 0.03])
    lifted = bool(rng.integers(2))
    released = bool(rng.integers(2))
    position = np.array([target.position_m[0] + offset[0], target.position_m[1] + offset[1],
                         target.position_m[2] + cube.size_m[2] / 2 + (0.05 if lifted else 0.0)])
    demo = Demonstration(_info())
    for i in range(5):
        last = i == 4
        demo.append(DemoStep(0.1 * i, PROFILE.home_rad, not released if last else True,
                             objects={"cube": ObjectPose(position if last else np.asarray(cube.position_m),
                                                         np.array([0, 0, 0, 1.0]))}))
    figures = compute_figures("place", demo, MODEL, scene)
    assert figures.placement_error_m == pytest.approx(float(np.linalg.norm(offset)))
    expected = bool(np.linalg.norm(offset) <= scene.target_tolerance_m and not lifted and released)
    assert figures.success is expected


@pytest.mark.parametrize("seed", range(5))
def test_step_with_state_and_objects_round_trips(seed: int) -> None:
    rng = np.random.default_rng(seed)
    objects = {f"obj{k}": ObjectPose(rng.uniform(-1, 1, 3).round(6), rng.uniform(-1, 1, 4).round(6))
               for k in range(int(rng.integers(0, 3)))}
    step = DemoStep(float(rng.uniform(0, 10)), rng.uniform(-1, 1, 4), bool(rng.integers(2)),
                    rng.uniform(-1, 1, 4), float(rng.uniform(0.03, 0.07)), objects)
    back = DemoStep.from_json(step.to_json())
    assert np.allclose(back.measured_q_rad, step.measured_q_rad) and back.gripper_width_m == step.gripper_width_m
    assert set(back.objects) == set(objects)
    for name, pose in objects.items():
        assert np.allclose(back.objects[name].position_m, pose.position_m, atol=1e-6)


def test_old_steps_without_the_new_fields_still_read() -> None:
    step = DemoStep.from_json({"t_s": 0.5, "q_rad": [0.0, 0.1, 0.2, 0.3], "gripper_closed": False})
    assert step.measured_q_rad is None and step.gripper_width_m is None and step.objects == {}
    info = DemoInfo.from_json({"robot": "px100", "joint_names": ["a"], "app_version": "0.0", "created_utc": "x"})
    assert info.scene == ""


@pytest.mark.parametrize("bad", [[1, 2, 3], [1, 2, 3, 4, 5, 6, float("nan")], "pose"])
def test_a_bad_object_pose_is_a_clear_error(bad: object) -> None:
    with pytest.raises(DemonstrationError, match="7 finite numbers"):
        DemoStep.from_json({"t_s": 0.0, "q_rad": [0.0] * 4, "gripper_closed": False, "objects": {"cube": bad}})


def test_measured_state_must_match_the_arm() -> None:
    demo = Demonstration(_info())
    with pytest.raises(DemonstrationError, match="measured"):
        demo.append(DemoStep(0.0, PROFILE.home_rad, False, np.zeros(3)))
