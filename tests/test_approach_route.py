"""P may be pressed with the arm anywhere: where the straight way to the first pose runs through
the scene, the approach goes by the arm's home pose if that way is clear, and is refused before
anything moves if it is not. Start and first poses drawn at random (collision-free, clear of the
cube), not picked by hand; each case played on the simulated arm."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.playback import PlaybackEvent, Player
from handteach.teach.preflight import APPROACH_BLOCKED, ClearanceModel, PreflightOptions, preflight

CLEAR_OF_CUBE_M = 0.08   # neither pose puts the gripper near the cube (the arm is teleported there)


def _cases(seed: int, wanted: int, max_tries: int = 4000) -> tuple[list, list]:
    """(by_home, blocked): random start/first pairs whose straight way is blocked, with the way by
    home clear or blocked too."""
    profile, scene = load_profile("px100"), load_scene("seed_b")
    clearance = ClearanceModel(profile, scene, 0.02)
    model = RobotModel(profile)
    cube_m = np.asarray(next(o for o in scene.objects if o.name == "cube").position_m)
    home = np.asarray(profile.home_rad, dtype=float)
    rng = np.random.default_rng(seed)
    by_home: list[tuple[np.ndarray, np.ndarray]] = []
    blocked: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(max_tries):
        if len(by_home) >= wanted and len(blocked) >= 1:
            break
        start, first = rng.uniform(profile.lower_rad, profile.upper_rad, size=(2, profile.dof))
        if any(np.min(clearance.distances_m(q) - clearance.required_m) < 0.005
               or np.linalg.norm(model.frame_position(q) - cube_m) < CLEAR_OF_CUBE_M for q in (start, first)):
            continue
        demo = _one_step(profile, first)
        direct = preflight(demo, profile, scene, start, PreflightOptions(), clearance)
        if direct.first is None or not direct.first.detail.startswith(APPROACH_BLOCKED):
            continue
        via = preflight(demo, profile, scene, start, PreflightOptions(), clearance, via_rad=home)
        if via.ok and len(by_home) < wanted:
            by_home.append((start, first))
        elif via.first is not None and via.first.kind == "approach" and not blocked:
            blocked.append((start, first))
    return by_home, blocked


def _one_step(profile, q: np.ndarray) -> Demonstration:
    info = DemoInfo(profile.name, profile.arm_joints, "test", "now", scene="seed_b")
    return Demonstration(info, [DemoStep(0.0, q, False), DemoStep(0.5, q, False)])


@pytest.fixture(scope="module")
def cases() -> tuple[list, list]:
    by_home, blocked = _cases(seed=2026, wanted=3)
    assert len(by_home) == 3 and len(blocked) == 1, "random poses give both kinds of case"
    return by_home, blocked


def test_a_blocked_straight_way_goes_by_home_and_reaches_the_first_pose(cases) -> None:
    profile, scene = load_profile("px100"), load_scene("seed_b")
    for start, first in cases[0]:
        with SimDevice(profile, scene=scene) as arm:
            arm.set_joint_positions_now(start)
            arm.advance(0.2)
            events: list[PlaybackEvent] = []
            result = Player(arm).play(_one_step(profile, first), on_event=events.append)
            q_end = arm.state().q_rad
            platform_touched = "platform" in arm.arm_contacts()
        assert result.ok, f"from {np.round(start, 3)} to {np.round(first, 3)}: {result.failed}"
        approach = next(e for e in events if e.kind == "approach")
        assert "by its home pose" in approach.message
        assert np.max(np.abs(q_end - profile.clip(first))) < 0.03
        assert not platform_touched
        assert result.max_joint_drift_rad < 0.1


def test_a_blocked_way_with_no_clear_way_round_is_refused_before_anything_moves(cases) -> None:
    profile, scene = load_profile("px100"), load_scene("seed_b")
    start, first = cases[1][0]
    with SimDevice(profile, scene=scene) as arm:
        arm.set_joint_positions_now(start)
        arm.advance(0.2)
        q_before = arm.state().q_rad
        result = Player(arm).play(_one_step(profile, first))
        arm.advance(0.5)
        q_after = arm.state().q_rad
    assert not result.ok and result.failed is not None and result.failed.startswith("preflight refused")
    assert APPROACH_BLOCKED in result.failed
    assert np.max(np.abs(q_after - q_before)) < 0.01, "nothing moved"
