"""Grasp location recommendation and the feasibility F(q), on crafted cases and in PyBullet."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.robot.grasp import (
    GraspRecommender,
    box_candidates,
    box_signed_distance_m,
    grasp_feasibility,
    rank_candidates,
    robot_fingertips_m,
)
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene


@pytest.fixture(scope="module")
def scene():
    return load_scene("seed_b")


def test_candidates_are_antipodal_pairs_on_opposite_faces(scene) -> None:
    cube = scene.get("cube")
    candidates = box_candidates(cube, max_width_m=0.074)
    assert len(candidates) == 3 * 9            # three face pairs, a 3x3 grid on each
    for c in candidates:
        d = box_signed_distance_m(cube, np.array([c.contact_a_m, c.contact_b_m]))
        np.testing.assert_allclose(d, 0.0, atol=1e-12)              # both on the surface
        assert c.width_m == pytest.approx(0.04)
        np.testing.assert_allclose(c.contact_b_m - c.contact_a_m, c.closing_axis * c.width_m, atol=1e-12)
        # the closing line runs along a face normal of the (yawed) cube
        local = cube.pose()[:3, :3].T @ c.closing_axis
        assert np.max(np.abs(local)) == pytest.approx(1.0)
    # a gripper that opens less than the cube is wide gets no candidate; the platform is no graspable
    assert box_candidates(cube, max_width_m=0.03) == []
    assert all(c.object_name == "cube" for c in GraspRecommender(scene, 0.074).candidates)


def test_the_candidate_nearest_the_fingertips_ranks_first(scene) -> None:
    cube = scene.get("cube")
    candidates = box_candidates(cube, max_width_m=0.074)
    rng = np.random.default_rng(0)
    for k in rng.choice(len(candidates), 8, replace=False):
        chosen = candidates[k]
        noise = rng.normal(size=(2, 3)) * 0.002
        thumb, index = chosen.contact_a_m + noise[0], chosen.contact_b_m + noise[1]
        ranked = rank_candidates(candidates, thumb, index)
        assert ranked[0].candidate is chosen
        assert ranked[0].score > 0.9
        assert [r.score for r in ranked] == sorted((r.score for r in ranked), reverse=True)
        # thumb and index swapped: the same placement
        assert rank_candidates(candidates, index, thumb)[0].candidate is chosen
    # fingertips far from the cube: a recommendation still, with a low score
    far = GraspRecommender(scene, 0.074).recommend(np.array([0.0, -0.3, 0.3]), np.array([0.0, -0.3, 0.34]))
    assert far is not None and far.score < 0.01
    with pytest.raises(ValueError):
        rank_candidates(candidates, np.full(3, np.nan), np.zeros(3))
    assert GraspRecommender(load_scene("table"), 0.08).recommend(np.zeros(3), np.zeros(3)) is None


def test_feasibility_is_one_for_a_closed_grasp_on_the_cube_and_zero_beside_it(scene) -> None:
    """The PX100 closes on the cube in PyBullet: with the width the simulator reports, both
    fingertips lie on the cube (F = 1); the same grasp 3 cm aside, or open, gives F = 0."""
    from handteach.devices.sim import SimDevice
    from handteach.robot.pick_place import solve_wrist_fixed

    profile = load_profile("px100")
    model = RobotModel(profile)
    cube = scene.get("cube")
    cube_m = np.asarray(cube.position_m)
    radial = np.array([cube_m[0], cube_m[1], 0.0]) / np.hypot(cube_m[0], cube_m[1])
    q_seed = np.array([float(np.arctan2(cube_m[1], cube_m[0])), 0.0, 0.0, 0.0])
    q_pre, e1 = solve_wrist_fixed(model, cube_m - 0.03 * radial + [0, 0, 0.05], q_seed)
    q_grasp, e2 = solve_wrist_fixed(model, cube_m, q_pre)
    assert max(e1, e2) < 1e-3
    sim = SimDevice(profile, scene)
    sim.connect()
    try:
        sim.move_to(q_pre, 1.5, blocking=True)
        sim.move_to(q_grasp, 1.5, blocking=True)
        sim.close_gripper(blocking=True)
        sim.advance(0.5)
        width = sim.state().gripper_width_m
        q_now = sim.state().q_rad
        assert sim.finger_contacts("cube") == 2
    finally:
        sim.disconnect()
    assert width == pytest.approx(0.04, abs=0.004)
    assert grasp_feasibility(model, q_now, width, cube) == 1.0
    tips = robot_fingertips_m(model, q_now, width)
    assert np.all(np.abs(box_signed_distance_m(cube, tips)) < 0.005)
    # beside the cube: the same closure 3 cm along the cube's face
    tangential = np.cross([0.0, 0.0, 1.0], radial)
    q_beside, e3 = solve_wrist_fixed(model, cube_m + 0.03 * tangential, q_grasp)
    assert e3 < 1e-3
    assert grasp_feasibility(model, q_beside, width, cube) == 0.0
    # open fingers around the cube do not hold it
    assert grasp_feasibility(model, q_now, profile.gripper.open_width_m, cube) == 0.0


def test_the_qp_brings_the_gripper_around_the_cube_but_keeps_the_arm_clear(scene) -> None:
    """Approach stage through the retargeting QP with the Seed-B collision scene: the gripper
    may touch the graspable cube and come within 5 mm of the platform it stands on, so it
    reaches the grasp pose (F = 1 once closed); the rest of the arm keeps 2 cm."""
    from handteach.mapping.retarget import RetargetConfig, Retargeter
    from handteach.robot.pick_place import solve_wrist_fixed

    profile = load_profile("px100")
    model = RobotModel(profile)
    cube = scene.get("cube")
    cube_m = np.asarray(cube.position_m)
    radial = np.array([cube_m[0], cube_m[1], 0.0]) / np.hypot(cube_m[0], cube_m[1])
    q_seed = np.array([float(np.arctan2(cube_m[1], cube_m[0])), 0.0, 0.0, 0.0])
    q_pre, _ = solve_wrist_fixed(model, cube_m - 0.05 * radial + [0, 0, 0.05], q_seed)
    q_grasp, _ = solve_wrist_fixed(model, cube_m, q_pre)
    retargeter = Retargeter(model, scene, RetargetConfig(clearance_m=0.02, gripper_clearance_m=0.005))
    collision = retargeter.collision
    assert collision is not None
    collision.set_gripper_may_touch("cube", True)
    gripper = collision.gripper_links
    retargeter.reset(q_pre)
    retargeter.set_target(model.frame_pose(q_grasp))
    for _ in range(200):
        retargeter.step()
        for k, pair in enumerate(collision.pairs):
            if pair.second == "platform":
                limit = 0.005 if pair.first.rsplit("_", 1)[0] in gripper else 0.02
                assert collision.distances_m[k] >= limit
    assert np.linalg.norm(model.frame_position(retargeter.q_rad) - cube_m) < 0.002
    assert grasp_feasibility(model, retargeter.q_rad, 0.04, cube) == 1.0
