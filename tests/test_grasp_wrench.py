"""The grasp wrench space on crafted and random cases, checked against an independent LP over
the contact forces; the constraint rows against finite differences of the Panda's own
kinematics; and the constrained QP keeping its margin while random targets pull hard."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from handteach.mapping.retarget import (
    GraspError,
    GraspWrenchLimit,
    GraspWrenchSpace,
    HeldObject,
    RetargetConfig,
    Retargeter,
    box_inertia_kg_m2,
    required_wrench,
)
from handteach.mapping.retarget.grasp_wrench import friction_cone_edges
from handteach.mapping.retarget.state import KinematicState
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile

GRAVITY = np.array([0.0, 0.0, -9.81])


def _held(mu: float, mass_kg: float = 0.3, force_n: float = 10.0, com_z_m: float = 0.02,
          torsion_m: float | None = None) -> HeldObject:
    return HeldObject.between_fingers(mass_kg, box_inertia_kg_m2(mass_kg, np.array([0.04, 0.04, 0.08])),
                                      np.array([0.0, 0.0, com_z_m]), 0.04, mu, force_n, torsion_m=torsion_m)


def _gws(held: HeldObject, edges: int = 8) -> GraspWrenchSpace:
    return GraspWrenchSpace.from_contacts(held.contacts, held.com_m, edges=edges)


def _hanging_wrench(held: HeldObject, R_ee_to_world: np.ndarray) -> np.ndarray:
    """Gravity's demand on an object held still, in the EE frame."""
    w_world = required_wrench(held.mass_kg, R_ee_to_world @ held.inertia_kg_m2 @ R_ee_to_world.T,
                              R_ee_to_world @ held.com_m, np.zeros(3), np.zeros(3), np.zeros(3))
    return np.concatenate([R_ee_to_world.T @ w_world[:3], R_ee_to_world.T @ w_world[3:]])


def _lp_scale(held: HeldObject, direction: np.ndarray, edges: int) -> float:
    """Largest t with t * direction resisted, from the contact forces directly: w = sum of
    lambda_j g_j, lambda >= 0, each contact's lambdas summing to at most 1 (its force bound)."""
    gens = [c.generators(held.com_m, edges) for c in held.contacts]
    G = np.vstack(gens).T                                          # 6 x m
    m = G.shape[1]
    # variables [lambda (m), t]; maximise t
    cost = np.zeros(m + 1)
    cost[-1] = -1.0
    A_eq = np.hstack([G, -direction[:, None]])
    A_ub = np.zeros((len(gens), m + 1))
    start = 0
    for i, g in enumerate(gens):
        A_ub[i, start:start + g.shape[0]] = 1.0
        start += g.shape[0]
    result = linprog(cost, A_ub=A_ub, b_ub=np.ones(len(gens)), A_eq=A_eq, b_eq=np.zeros(6),
                     bounds=[(0, None)] * (m + 1), method="highs")
    assert result.status == 0
    return float(result.x[-1])


def test_symmetric_grasp_with_high_friction_holds_against_gravity_in_any_orientation() -> None:
    held = _held(mu=1.0, com_z_m=0.0)        # the COM midway between the pads
    gws = _gws(held)
    rng = np.random.default_rng(1)
    for R in Rotation.random(200, random_state=rng).as_matrix():
        assert gws.contains(_hanging_wrench(held, R), margin=0.3)


def test_without_friction_gravity_is_not_resisted() -> None:
    # mu -> 0 with the torsion going with it: the pads can only push along the grip axis
    for mu in (1e-2, 1e-3):
        held = _held(mu=mu, com_z_m=0.0, torsion_m=2.0 / 3.0 * mu * 0.005)
        gws = _gws(held)
        down_the_pads = _hanging_wrench(held, np.diag([1.0, -1.0, -1.0]))    # the gripper points down
        assert not gws.contains(down_the_pads)
        # the gripper horizontal, its pads vertical: gravity along the pads again
        sideways = _hanging_wrench(held, Rotation.from_euler("y", 90, degrees=True).as_matrix())
        assert not gws.contains(sideways)
    with pytest.raises(GraspError, match="span no 6-D"):
        _gws(_held(mu=0.0, torsion_m=0.0))


def test_light_grip_drops_what_a_firm_grip_holds() -> None:
    R_down = np.diag([1.0, -1.0, -1.0])
    weak, firm = _held(mu=0.3, force_n=4.0), _held(mu=0.3, force_n=10.0)
    # 0.3 kg needs 2.94 N along the pads: 2 x 0.3 x 4 N = 2.4 N cannot, 6 N can
    assert _gws(weak).margin(_hanging_wrench(weak, R_down)) < 0.0
    assert _gws(firm).margin(_hanging_wrench(firm, R_down)) > 0.0


@pytest.mark.parametrize("edges", [4, 6, 8])
def test_wrenches_just_inside_and_just_outside_are_classified_by_the_hull_as_by_the_lp(edges: int) -> None:
    rng = np.random.default_rng(edges)
    for _ in range(8):
        held = _held(mu=float(rng.uniform(0.2, 1.2)), force_n=float(rng.uniform(3.0, 40.0)),
                     com_z_m=float(rng.uniform(-0.03, 0.03)), torsion_m=float(rng.uniform(0.001, 0.02)))
        gws = _gws(held, edges)
        for _ in range(4):
            direction = rng.normal(size=6)
            direction[3:] *= 0.05                       # torques of the size the forces make
            t = _lp_scale(held, direction, edges)
            assert t > 0.0
            assert gws.contains(0.98 * t * direction)
            assert not gws.contains(1.02 * t * direction)
            # the margin measures the same distance: t * direction lies on the boundary
            assert gws.margin(t * direction) == pytest.approx(0.0, abs=1e-6)
            assert gws.margin(0.5 * t * direction) == pytest.approx(0.5, abs=1e-6)


def test_cone_edges_lie_inside_the_coulomb_cone() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        mu, k = float(rng.uniform(0.05, 2.0)), int(rng.integers(3, 16))
        d = friction_cone_edges(n, mu, k)
        normal = d @ n
        tangential = np.linalg.norm(d - normal[:, None] * n, axis=1)
        assert np.allclose(normal, 1.0)
        assert np.allclose(tangential, mu * math.cos(math.pi / k))


def _ee_kinematics(robot: RobotModel, frame: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T = robot.frame_pose(q, frame) if frame else robot.frame_pose(q)
    return T[:3, 3], T[:3, :3]


def test_constraint_rows_match_finite_differences_on_the_panda() -> None:
    """w(dq) = K dq + k0 against the wrench from finite differences of the EE pose: positions
    three steps apart give the acceleration, rotations the angular velocity and acceleration."""
    profile = load_profile("panda")
    robot = RobotModel(profile)
    held = _held(mu=0.5, com_z_m=0.03)
    limit = GraspWrenchLimit(held, profile.ee_frame, margin=0.2)
    state = KinematicState(robot)
    rng = np.random.default_rng(7)
    dt = 0.01
    for _ in range(20):
        q = rng.uniform(profile.lower_rad + 0.3, profile.upper_rad - 0.3)
        v_prev = rng.uniform(-0.05, 0.05, size=profile.dof)
        dq = v_prev * dt + rng.uniform(-1e-5, 1e-5, size=profile.dof)
        state.update(q)
        K, k0 = limit.wrench_map(state, v_prev, dt)
        w_rows = K @ dq + k0
        # finite differences: q_prev -> q -> q + dq
        p_prev, R_prev = _ee_kinematics(robot, "", q - v_prev * dt)
        p_now, R_now = _ee_kinematics(robot, "", q)
        p_next, R_next = _ee_kinematics(robot, "", q + dq)
        a_ee = (p_next - 2.0 * p_now + p_prev) / dt**2
        omega_prev = Rotation.from_matrix(R_now @ R_prev.T).as_rotvec() / dt
        omega_next = Rotation.from_matrix(R_next @ R_now.T).as_rotvec() / dt
        alpha = (omega_next - omega_prev) / dt
        inertia_world = R_now @ held.inertia_kg_m2 @ R_now.T
        w_world = required_wrench(held.mass_kg, inertia_world, R_now @ held.com_m, a_ee, alpha, omega_prev)
        w_fd = np.concatenate([R_now.T @ w_world[:3], R_now.T @ w_world[3:]])
        scale = np.abs(w_fd).max()
        assert np.allclose(w_rows, w_fd, atol=2e-3 * scale), (w_rows, w_fd)
        # the rows are the margin condition: G dq <= h  <=>  margin(w) >= 0.2
        G, h = limit.all_rows(state, v_prev, dt)
        assert np.allclose(G @ dq - h, limit._scaled_A @ w_rows - 0.8, atol=1e-9)


def test_constrained_qp_keeps_the_margin_under_random_pulls() -> None:
    profile = load_profile("panda")
    retargeter = Retargeter(RobotModel(profile), None, RetargetConfig(collision=False, task_rate_per_s=None,
                                                                      dt_s=1.0 / 60.0, grasp_margin=0.2))
    # 0.3 kg on a 6 N-capable grip: at rest it uses about half, any brisk move would slip it
    held = _held(mu=0.3, mass_kg=0.3, com_z_m=0.05, torsion_m=0.01)
    gws = GraspWrenchSpace.from_contacts(held.contacts, held.com_m, edges=6)
    retargeter.reset(profile.home_rad)
    rest = gws.margin(_hanging_wrench(held, retargeter.ee_pose()[:3, :3]))
    assert rest > 0.3
    rng = np.random.default_rng(11)
    unconstrained_worst = math.inf
    for constrained in (False, True):
        retargeter.reset(profile.home_rad)
        retargeter.set_held_object(held if constrained else None)
        probe = GraspWrenchLimit(held, profile.ee_frame, margin=0.0, edges=6)
        start = retargeter.ee_pose()
        margins = []
        for _ in range(6):
            target = start.copy()
            target[:3, 3] += rng.uniform(-0.12, 0.12, size=3)
            retargeter.set_target(target)
            for _ in range(30):
                solver = retargeter.solver
                solver.state.update(solver.q_rad)
                v_prev = solver.v_rad_s.copy()
                result = retargeter.step()
                margins.append(probe.margin_of(solver.state, v_prev, result.dq_rad, 1.0 / 60.0))
                assert result.solved
        if constrained:
            assert retargeter.grasp_margin is not None
            # the margin the retargeter reports is the one of its last step
            # what the retargeter reports is the margin of its last step
            assert retargeter.grasp_margin == pytest.approx(margins[-1], abs=1e-9)
            assert min(margins) >= 0.2 - 1e-4
        else:
            assert retargeter.grasp_margin is None
            unconstrained_worst = min(margins)
    assert unconstrained_worst < 0.0          # the pulls were hard enough to matter


def test_letting_go_removes_the_rows() -> None:
    profile = load_profile("panda")
    retargeter = Retargeter(RobotModel(profile), None, RetargetConfig(collision=False))
    retargeter.set_held_object(_held(mu=0.5))
    assert retargeter.held_object is not None
    retargeter.step()
    assert retargeter.grasp_margin is not None
    retargeter.set_held_object(None)
    assert retargeter.held_object is None and retargeter.grasp_margin is None
    assert retargeter.solver.grasp is None
    retargeter.step()
    assert retargeter.grasp_margin is None


@pytest.mark.parametrize(("field", "value", "message"), [
    ("mass_kg", -1.0, "mass_kg"), ("mass_kg", math.nan, "mass_kg"), ("mu", -0.1, "mu"),
    ("max_force_n", math.inf, "max_force_n")])
def test_bad_held_objects_are_refused_by_name(field: str, value: float, message: str) -> None:
    kwargs = {"mass_kg": 0.3, "mu": 0.5, "max_force_n": 10.0}
    kwargs[field] = value
    with pytest.raises(GraspError, match=message):
        HeldObject.between_fingers(kwargs["mass_kg"], np.eye(3) * 1e-4, np.zeros(3), 0.04, kwargs["mu"],
                                   kwargs["max_force_n"])
    with pytest.raises(GraspError, match="grip width"):
        HeldObject.between_fingers(0.3, np.eye(3) * 1e-4, np.zeros(3), 0.0, 0.5, 10.0)
