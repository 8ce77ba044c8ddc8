"""A scripted hand path straight through the Seed-B platform: the QP keeps every link at
least the clearance away (measured by PyBullet's exact distance) and still reaches the goal
on the far side, going around the obstacle."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.mapping.retarget import CollisionLimit, RetargetConfig, Retargeter
from handteach.mapping.retarget.state import KinematicState
from handteach.robot.ik import solve_ik
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene

CLEARANCE_M = 0.02


def _pose(position: np.ndarray, pitch_rad: float) -> np.ndarray:
    """Tool pose at a position, facing away from the base, tilted down by the pitch."""
    yaw = np.arctan2(position[1], position[0])
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch_rad), np.sin(pitch_rad)
    T = np.eye(4)
    T[:3, :3] = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    T[:3, 3] = position
    return T


def _pybullet_clearance_m(sim: SimDevice, objects: list[str]) -> float:
    c = sim.client
    nearest = np.inf
    for name in objects:
        for point in c.getClosestPoints(sim.robot_id, sim.object_ids[name], distance=0.2):
            if point[3] >= 0:   # a moving link (the base stays put)
                nearest = min(nearest, point[8])
    return float(nearest)


@pytest.fixture(scope="module")
def px100():
    profile = load_profile("px100")
    scene = load_scene("seed_b")
    sim = SimDevice(profile, scene)
    sim.connect()
    yield profile, scene, sim
    sim.disconnect()


def test_path_through_the_platform_keeps_clearance_and_reaches_the_far_side(px100) -> None:
    profile, scene, sim = px100
    model = RobotModel(profile)
    retargeter = Retargeter(model, scene, RetargetConfig(clearance_m=CLEARANCE_M))
    platform = scene.get("platform")
    radius = 0.20       # the arc crosses the platform's near half (it spans 0.187..0.267 m)
    height, pitch = 0.08, 0.6   # well below the platform's top (0.13 m)

    def on_arc(angle_deg: float) -> np.ndarray:
        a = np.radians(angle_deg)
        return np.array([radius * np.cos(a), radius * np.sin(a), height])

    start_deg, goal_deg = -10.0, 80.0
    # the straight path really goes through the platform: its middle lies inside the box
    azimuth = np.degrees(np.arctan2(platform.position_m[1], platform.position_m[0]))
    inside = (np.linalg.inv(platform.pose()) @ np.append(on_arc(azimuth), 1.0))[:3]
    assert np.all(np.abs(inside) < platform.half_extents_m)

    q_start, error = solve_ik(model, on_arc(start_deg), profile.home_rad, pitch_rad=pitch)
    assert error < 1e-4
    retargeter.reset(q_start)
    goal = on_arc(goal_deg)
    frames = 90          # 3 s of hand motion at 30 Hz, then 5 s holding the goal
    clearances: list[float] = []
    exact: list[float] = []
    for k in range(frames + 150):
        s = min(k / frames, 1.0)
        retargeter.set_target(_pose(on_arc(start_deg + s * (goal_deg - start_deg)), pitch))
        q = retargeter.step().q_rad
        sim.set_joint_positions_now(q)
        clearances.append(_pybullet_clearance_m(sim, ["platform", "cube"]))
        assert retargeter.collision is not None
        exact.append(min(d for d, pair in zip(retargeter.collision.distances_m, retargeter.collision.pairs,
                                               strict=True) if pair.second in ("platform", "cube")))
    clearances_m = np.array(clearances)
    assert clearances_m.min() >= CLEARANCE_M, f"closest approach {clearances_m.min() * 1000:.2f} mm"
    assert min(exact) >= CLEARANCE_M       # and by the analytic (coal) distance
    # it really went close (the constraint was active), not on a wide detour
    assert clearances_m.min() < CLEARANCE_M + 0.005
    reached = model.frame_position(retargeter.q_rad)
    assert np.linalg.norm(reached - goal) < 0.002


def test_panda_hand_driven_into_its_own_shoulder_keeps_self_clearance() -> None:
    """A target inside the Panda's own shoulder: the hand stops at the clearance from links
    1 and 2 (PyBullet's distance between the robot's own links), and from the table."""
    profile = load_profile("panda")
    scene = load_scene("table")
    model = RobotModel(profile)
    retargeter = Retargeter(model, scene, RetargetConfig(clearance_m=CLEARANCE_M))
    retargeter.reset(profile.home_rad)
    collision = retargeter.collision
    assert collision is not None
    pairs = [p for k, p in enumerate(collision.pairs) if collision._active[k]]
    assert any(p.self_collision for p in pairs)
    sim = SimDevice(profile, scene)
    sim.connect()
    try:
        c = sim.client
        T_home = model.frame_pose(profile.home_rad)
        goal = np.array([0.0, 0.0, 0.25])          # between link 1 and link 2
        closest_self = np.inf
        closest_table = np.inf
        for k in range(200):
            s = min(k / 60, 1.0)
            T = T_home.copy()
            T[:3, 3] = (1 - s) * T_home[:3, 3] + s * goal
            retargeter.set_target(T)
            sim.set_joint_positions_now(retargeter.step().q_rad)
            for pair in pairs:
                link_a = pair.first.rsplit("_", 1)[0]
                if pair.self_collision:
                    link_b = pair.second.rsplit("_", 1)[0]
                    points = c.getClosestPoints(sim.robot_id, sim.robot_id, 0.2, linkIndexA=sim.link_ids[link_a],
                                                linkIndexB=sim.link_ids[link_b])
                    closest_self = min([closest_self, *(p[8] for p in points)])
                else:
                    points = c.getClosestPoints(sim.robot_id, sim.object_ids["ground"], 0.2,
                                                linkIndexA=sim.link_ids[link_a])
                    closest_table = min([closest_table, *(p[8] for p in points)])
    finally:
        sim.disconnect()
    assert closest_self >= CLEARANCE_M, f"self clearance {closest_self * 1000:.2f} mm"
    assert closest_self < CLEARANCE_M + 0.005          # the hand did press towards the shoulder
    assert closest_table >= CLEARANCE_M
    # it stopped short of the goal rather than passing through itself
    assert np.linalg.norm(model.frame_position(retargeter.q_rad) - goal) > 0.05


def test_panda_mesh_distances_never_exceed_the_closest_vertices() -> None:
    """A distance between two convex hulls is at most that of their closest vertices; carried
    along a random walk (the GJK solver starts from its last support points), the measure
    is the same as from a fresh start. Both failed on the Panda's link 6 (by up to 15 cm)
    while its hull kept the mesh's interior vertices."""
    import pinocchio as pin

    profile = load_profile("panda")
    model = RobotModel(profile)
    limit = CollisionLimit(model, None, include_table=False)
    gm = limit.geometry_model
    vertices = [np.asarray(o.geometry.points()) for o in gm.geometryObjects]
    state = KinematicState(model)
    walked = pin.GeometryData(gm)
    rng = np.random.default_rng(17)
    q = rng.uniform(profile.lower_rad, profile.upper_rad)
    checked = 0
    for _ in range(40):
        q = np.clip(q + rng.normal(size=profile.dof) * 0.3, profile.lower_rad, profile.upper_rad)
        state.update(q)
        fresh = limit._compute_distances(state)
        pin.updateGeometryPlacements(model.model, state.data, gm, walked)
        pin.computeDistances(gm, walked)
        for k, (a, b) in enumerate(limit._pair_ids):
            if not limit._active[k] or fresh[k] <= 0.0:
                continue
            A = vertices[a] @ limit.geometry_data.oMg[a].rotation.T + limit.geometry_data.oMg[a].translation
            B = vertices[b] @ limit.geometry_data.oMg[b].rotation.T + limit.geometry_data.oMg[b].translation
            closest = float(np.sqrt(((A[:, None] - B[None]) ** 2).sum(-1).min()))
            assert fresh[k] <= closest + 1e-6, f"{limit.pairs[k]}: {fresh[k]:.4f} m > {closest:.4f} m"
            assert walked.distanceResults[k].min_distance == pytest.approx(fresh[k], abs=1e-5)
            checked += 1
    assert checked > 100
