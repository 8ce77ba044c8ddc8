"""The collision broad phase (distance bounds carried from step to step) against measuring
every pair each step: the same rows, the same distances within influence, the same commands,
on random walks of the arm near the Seed-B platform, its cube and the table.

GJK's distance is exact only to its tolerance, and coal's solver carries state from one
query to the next, so the same pair measured twice at the same pose may differ by about a
micrometre (measuring every pair each step does too): distances compare to 10 um and the
commands to 1e-6 rad, not to the bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from handteach.mapping.retarget import CollisionLimit, RetargetConfig, Retargeter
from handteach.mapping.retarget.state import KinematicState
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene

DT_S = 1.0 / 30.0
GJK_M = 1e-5
ROBOTS = ["px100", "panda"]


def _near_obstacle_q(limit: CollisionLimit, state: KinematicState, profile, rng: np.random.Generator) -> np.ndarray:
    """A random pose with some link within 5 cm of the platform or the cube."""
    objects = [k for k, p in enumerate(limit.pairs) if p.second in ("platform", "cube")]
    for _ in range(2000):
        q = rng.uniform(profile.lower_rad, profile.upper_rad)
        state.update(q)
        if limit._compute_distances(state)[objects].min() < 0.05:
            return q
    raise AssertionError("no pose near the obstacles found")


def _walk(profile, q: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One step of a random walk: mostly within the velocity limit, now and then faster."""
    scale = rng.choice([0.3, 1.0, 3.0], p=[0.4, 0.5, 0.1])
    dq = rng.uniform(-1.0, 1.0, profile.dof) * profile.velocity_rad_s * DT_S * scale
    return np.clip(q + dq, profile.lower_rad, profile.upper_rad)


@pytest.mark.parametrize("robot", ROBOTS)
def test_culled_pairs_give_the_rows_of_every_pair_measured(robot: str) -> None:
    profile = load_profile(robot)
    model = RobotModel(profile)
    scene = load_scene("seed_b")
    culled = CollisionLimit(model, scene)
    full = CollisionLimit(model, scene)
    assert culled.culling
    full.culling = False
    state = KinematicState(model)
    rng = np.random.default_rng(29 if robot == "px100" else 31)
    q = _near_obstacle_q(full, state, profile, rng)
    cube = scene.get("cube")
    steps = with_rows = several_rows = 0
    measured_culled = measured_full = 0
    for step in range(600):
        event = rng.uniform()
        if event < 0.02:            # a jump (a reset of the command stream)
            q = _near_obstacle_q(full, state, profile, rng)
        elif event < 0.04:          # the cube pushed or carried elsewhere
            T = cube.pose()
            T[:3, 3] += rng.uniform(-0.05, 0.05, 3)
            for limit in (culled, full):
                limit.set_object_pose("cube", T)
        elif event < 0.06:          # the gripper allowed to touch the cube, or not any more
            allowed = bool(rng.uniform() < 0.5)
            for limit in (culled, full):
                limit.set_gripper_may_touch("cube", allowed)
        else:
            q = _walk(profile, q, rng)
        state.update(q)
        _, h_full = full.compute_qp_inequalities(state, DT_S)
        h_full = h_full.copy()
        G, h = culled.compute_qp_inequalities(state, DT_S)
        # the same pairs get rows, in the same order, with the same right-hand sides
        assert culled.row_pairs == full.row_pairs, f"step {step}"
        np.testing.assert_allclose(h, h_full, rtol=0.0, atol=GJK_M)
        exact, bound = full.distances_m, culled.distances_m
        within = exact < culled.influence_m
        np.testing.assert_allclose(bound[within], exact[within], rtol=0.0, atol=GJK_M)
        # elsewhere a lower bound, never above the true distance (else a near pair could be missed)
        assert np.all(bound[~within] <= exact[~within] + GJK_M)
        assert np.all(bound[~within] >= culled.influence_m)
        left_out = ~culled._active
        assert np.all(np.isinf(bound[left_out]))
        # each row is the distance's rate as the per-point Jacobian gives it
        results = culled.geometry_data.distanceResults
        for row, k in enumerate(culled.row_pairs):
            res = results[k]
            a, b = culled._pair_ids[k]
            j1, j2 = culled._geom_joint[a], culled._geom_joint[b]
            expected = np.zeros(profile.dof)
            if j2 > 0:
                expected += state.point_direction_row(j2, res.getNearestPoint2(), res.normal)
            if j1 > 0:
                expected -= state.point_direction_row(j1, res.getNearestPoint1(), res.normal)
            np.testing.assert_allclose(-G[row], expected, rtol=0.0, atol=1e-12)
        assert not G[len(culled.row_pairs):].any() and np.all(h[len(culled.row_pairs):] == 1.0)  # spare rows
        steps += 1
        with_rows += bool(culled.row_pairs)
        several_rows += len(culled.row_pairs) >= 2
        measured_culled += culled.exact_pairs
        measured_full += full.exact_pairs
    # the walk stayed near things (rows were there to compare) and the culling did skip pairs
    assert with_rows > 0.5 * steps and several_rows > 0.1 * steps
    assert measured_culled < 0.8 * measured_full


@pytest.mark.parametrize("robot", ROBOTS)
def test_culled_broad_phase_gives_the_same_commands(robot: str) -> None:
    """Fuzzed targets about the platform: the arm's commands with and without the culling agree."""
    profile = load_profile(robot)
    model = RobotModel(profile)
    scene = load_scene("seed_b")
    retargeters = [Retargeter(model, scene, RetargetConfig(dt_s=DT_S)) for _ in range(2)]
    assert retargeters[1].collision is not None
    retargeters[1].collision.culling = False
    rng = np.random.default_rng(37 if robot == "px100" else 41)
    platform = np.asarray(scene.get("platform").position_m)
    T = model.frame_pose(profile.home_rad)
    rows = 0
    for step in range(300):
        if step % 15 == 0:      # a new target beside, above or inside the platform
            T = T.copy()
            T[:3, 3] = platform + rng.uniform([-0.08, -0.08, -0.05], [0.08, 0.08, 0.12])
        commands = []
        for r in retargeters:
            r.set_target(T)
            commands.append(r.step(DT_S).q_rad)
        # a binding clearance row moves by xi times GJK's noise, and the step with it
        np.testing.assert_allclose(commands[0], commands[1], rtol=0.0, atol=1e-6)
        assert retargeters[0].collision is not None
        rows += bool(retargeters[0].collision.row_pairs)
    assert rows > 30       # the clearance rows were in play
