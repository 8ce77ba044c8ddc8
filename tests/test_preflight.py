"""Preflight refuses a demonstration that the connected arm and scene cannot take, with the
first offending step and its kind; a clean one passes. Checked through the API and
``handteach play --preflight-only --json``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handteach.cli import main
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.preflight import ClearanceModel, PreflightOptions, preflight
from handteach.teach.store import DemoLibrary, write_demonstration

# a pose with the gripper inside Seed B's platform (checked against PyBullet below)
INSIDE_PLATFORM = np.array([0.723, 0.145, 0.89, -0.824])


@pytest.fixture(scope="module")
def px100():
    return load_profile("px100")


@pytest.fixture(scope="module")
def seed_b():
    return load_scene("seed_b")


@pytest.fixture(scope="module")
def clearance(px100, seed_b):
    return ClearanceModel(px100, seed_b, 0.02)


def _demo(profile, poses, dt_s=0.1) -> Demonstration:
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now"))
    for k, q in enumerate(poses):
        demo.append(DemoStep(k * dt_s, np.asarray(q, dtype=float), k > len(poses) // 2))
    return demo


def _clean_poses(rng, n):
    """A wandering path on the side away from the platform, arm raised, within limits."""
    waist = np.cumsum(rng.uniform(-0.05, 0.05, n)) - 1.0
    return [np.array([w, rng.uniform(-0.3, 0.0), rng.uniform(-0.3, 0.0), rng.uniform(-0.3, 0.3)])
            for w in np.clip(waist, -1.6, -0.4)]


@pytest.mark.parametrize("seed", range(4))
def test_clean_random_demonstration_passes(seed, px100, seed_b, clearance):
    rng = np.random.default_rng(seed)
    poses = _clean_poses(rng, int(rng.integers(5, 40)))
    report = preflight(_demo(px100, poses), px100, seed_b, poses[0] + rng.uniform(-0.3, 0.3, 4),
                       clearance=clearance)
    assert report.ok, report.problems
    assert report.samples_checked >= len(poses)
    assert 0.02 <= report.min_clearance_m < 1.0


@pytest.mark.parametrize("seed", range(6))
def test_step_past_a_limit_is_refused_at_that_step(seed, px100, seed_b, clearance):
    rng = np.random.default_rng(100 + seed)
    poses = _clean_poses(rng, 30)
    bad = int(rng.integers(1, 30))
    joint = int(rng.integers(1, 4))
    over = rng.uniform(0.01, 0.5)
    poses[bad] = poses[bad].copy()
    poses[bad][joint] = (px100.upper_rad[joint] + over) if rng.random() < 0.5 else (px100.lower_rad[joint] - over)
    report = preflight(_demo(px100, poses), px100, seed_b, poses[0], clearance=clearance)
    limits = [p for p in report.problems if p.kind == "limit"]
    assert limits and limits[0].step == bad
    assert limits[0].t_s == pytest.approx(bad * 0.1)
    assert px100.arm_joints[joint] in limits[0].detail
    assert not report.ok


@pytest.mark.parametrize("seed", range(3))
def test_path_through_an_obstacle_is_refused(seed, px100, seed_b, clearance):
    rng = np.random.default_rng(200 + seed)
    poses = _clean_poses(rng, 25)
    k = int(rng.integers(3, 25))
    poses[k] = INSIDE_PLATFORM
    report = preflight(_demo(px100, poses), px100, seed_b, poses[0], clearance=clearance)
    assert not report.ok
    first = report.first
    assert first is not None and first.kind == "collision"
    # the way towards step k (or step k itself) is the first to touch the platform
    assert first.step == k, report.problems
    assert "platform" in first.detail
    # the same scene has no platform without its obstacles: the path is then clear of it
    empty = load_scene("table")
    assert preflight(_demo(px100, poses[:k]), px100, empty, poses[0]).ok


def test_the_obstacle_pose_really_collides_in_the_simulator(px100):
    """The crafted pose is inside the platform by PyBullet's own measure, not only by coal's."""
    from handteach.devices.sim import SimDevice

    sim = SimDevice(px100, scene="seed_b")
    sim.connect()
    try:
        sim.set_joint_positions_now(INSIDE_PLATFORM)
        points = sim.client.getClosestPoints(sim.robot_id, sim.object_ids["platform"], 0.0)
        assert points and min(p[8] for p in points) < 0.0
    finally:
        sim.disconnect()


def test_far_first_pose_is_an_approach_problem(px100, seed_b, clearance):
    rng = np.random.default_rng(7)
    poses = _clean_poses(rng, 10)
    poses[0] = np.array([-3.0, -0.2, -0.2, 0.0])
    measured = np.array([2.9, -0.2, -0.2, 0.0])      # 5.9 rad away on the waist
    report = preflight(_demo(px100, poses), px100, seed_b, measured, clearance=clearance)
    assert report.first is not None and report.first.kind == "approach"
    assert report.first.step == 0 and "waist" in report.first.detail
    # faster approaches than the joints allow are refused too
    fast = PreflightOptions(approach_time_s=2.0, approach_speed_rad_s=10.0)
    report = preflight(_demo(px100, poses), px100, seed_b, measured, fast, clearance=clearance)
    assert report.first is not None and report.first.kind == "approach" and "rad/s" in report.first.detail


def test_recording_of_another_arm_is_a_robot_problem(px100, seed_b):
    panda = load_profile("panda")
    demo = _demo(panda, [panda.home_rad, panda.home_rad + 0.1])
    report = preflight(demo, px100, seed_b, px100.sleep_rad)
    assert [p.kind for p in report.problems] == ["robot"]
    assert "panda" in report.problems[0].detail


def _cli(capsys, *argv):
    code = main(list(argv))
    return code, capsys.readouterr().out


def test_play_preflight_only_json(capsys, px100):
    library = DemoLibrary()
    rng = np.random.default_rng(11)
    poses = _clean_poses(rng, 12)
    write_demonstration(library.path_of("clean"), _demo(px100, poses))
    poses[5] = INSIDE_PLATFORM
    write_demonstration(library.path_of("through"), _demo(px100, poses))
    panda = load_profile("panda")
    write_demonstration(library.path_of("panda"), _demo(panda, [panda.home_rad] * 3))

    code, out = _cli(capsys, "play", "clean", "--preflight-only", "--json")
    assert code == 0 and json.loads(out)["ok"] is True
    code, out = _cli(capsys, "play", "through", "--preflight-only", "--json")
    report = json.loads(out)
    assert code == 1 and report["ok"] is False
    assert report["problems"][0]["kind"] == "collision" and report["problems"][0]["step"] == 5
    assert set(report["problems"][0]) == {"step", "t_s", "kind", "detail"}
    # a panda recording offered to the PX100: a robot problem, not a crash
    code, out = _cli(capsys, "play", "panda", "--robot", "px100", "--preflight-only", "--json")
    report = json.loads(out)
    assert code == 1 and [p["kind"] for p in report["problems"]] == ["robot"]
    # a refused preflight never moves the arm: the replay itself refuses too
    code, out = _cli(capsys, "play", "through", "--json")
    assert code == 1 and json.loads(out)["problems"][0]["step"] == 5


@pytest.mark.parametrize("seed", range(3))
def test_an_arm_that_just_set_a_part_down_may_lift_away_but_not_press_in(px100, seed_b, clearance, seed) -> None:
    """The measured pose of an arm whose fingers rest on the table (a part just put down) is itself
    'in' the table by a millimetre of model margin: the approach that lifts away is fine, one that
    presses the fingers further in is refused."""
    rng = np.random.default_rng(seed)
    waist = rng.uniform(-1.2, -0.4)       # over the table, away from the platform
    lifted = np.array([waist, -0.3, 0.3, 0.0])
    pressed = np.array([waist, 0.9, 0.6, 0.9])   # the gripper well into the table

    def table_distance(q):
        d, _, label = clearance.worst(q)
        return d, label

    assert table_distance(lifted)[0] > 0.02 and table_distance(pressed)[0] < -0.01
    low, high = 0.0, 1.0                  # bisect to fingers 0.5–3 mm into the table
    for _ in range(40):
        mid = 0.5 * (low + high)
        d, _ = table_distance(lifted + mid * (pressed - lifted))
        if d > -0.0005:
            low = mid
        elif d < -0.003:
            high = mid
        else:
            break
    resting = lifted + mid * (pressed - lifted)
    d, label = table_distance(resting)
    assert -0.003 <= d <= -0.0005 and "table" in label, (d, label)
    away = preflight(_demo(px100, [lifted, lifted]), px100, seed_b, resting, clearance=clearance)
    assert away.ok, away.first
    deeper = preflight(_demo(px100, [pressed, pressed]), px100, seed_b, resting, clearance=clearance)
    assert not deeper.ok and deeper.first.kind == "approach" and "table" in deeper.first.detail
