"""Seed B's pick-and-place as joint poses: the act the demo hand performs and the validation records.

Planned with the wrist fixed (Seed B's wrist_angle is 0): each pose reaches a position with
waist, shoulder and elbow alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from handteach.robot.ik import solve_ik
from handteach.robot.kinematics import RobotModel, pitch_of
from handteach.robot.profile import RobotProfile, load_profile
from handteach.robot.scene import Scene, load_scene

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class JointTarget:
    """One pose of a Seed-B motion to act out: arm joints and the gripper."""

    q_rad: tuple[float, ...] | FloatArray
    gripper_closed: bool = False
    move_s: float = 1.0
    hold_s: float = 0.5
    active: bool = True


def solve_wrist_fixed(model: RobotModel, target_position_m: FloatArray, q_start_rad: FloatArray,
                      wrist_angle_rad: float = 0.0) -> tuple[FloatArray, float]:
    """Joint pose with the wrist at a fixed angle that reaches a position (Seed B's wrist is 0).

    Starts from solve_ik's answer, then runs damped least squares on waist, shoulder and
    elbow alone (three joints for three coordinates) with the wrist held; returns (q, error [m]).
    """
    target = np.asarray(target_position_m, dtype=float)
    q, _ = solve_ik(model, target, q_start_rad)
    q = q.copy()
    q[3] = wrist_angle_rad
    for _ in range(200):
        residual = target - model.frame_position(q)
        if np.linalg.norm(residual) < 1e-7:
            break
        J = model.frame_jacobian(q)[:3, :3]
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), residual)
        q[:3] = np.clip(q[:3] + dq, model.lower_rad[:3], model.upper_rad[:3])
    return q, float(np.linalg.norm(model.frame_position(q) - target))


def pick_and_place_targets(profile: RobotProfile, scene: Scene) -> list[JointTarget]:
    """The joint poses of Seed B's pick-and-place in this scene, for this arm.

    The Seed-B wrist is fixed, so the tool's pitch follows from the position: about 13° at
    the grasp (fingers centred on the cube, closing on its side faces) and about 44° at the
    destination on the table. The held cube keeps its pitch relative to the fingers, so it
    arrives tilted by the difference Δ. Released a little above the table it lands on its
    lower edge and tips back onto its face, moving its centre towards the base by
    h(1 - cos Δ + sin Δ) (h: half the cube's edge). The place pose is shifted outwards by
    that amount, as an operator who watched the cube land would do.
    """
    model = RobotModel(profile)
    cube = scene.get("cube")
    target = scene.target
    if target is None:
        raise ValueError(f"scene '{scene.name}' has no target")
    cube_m = np.asarray(cube.position_m, dtype=float)
    h = 0.5 * float(cube.size_m[2])
    goal_m = np.array([target.position_m[0], target.position_m[1], 0.0])
    radial = goal_m / np.linalg.norm(goal_m)

    def reach(position: FloatArray, q_start: FloatArray) -> FloatArray:
        q, error_m = solve_wrist_fixed(model, position, q_start)
        if error_m > 1e-3:
            raise RuntimeError(f"{profile.name} cannot reach {np.round(position, 3)} with its wrist fixed")
        return q

    def toward_base(p: FloatArray, back_m: float, up_m: float) -> FloatArray:
        r = np.array([p[0], p[1], 0.0]) / np.hypot(p[0], p[1])
        return p - back_m * r + np.array([0.0, 0.0, up_m])

    q_seed = np.array([float(np.arctan2(cube_m[1], cube_m[0])), 0.0, 0.0, 0.0])
    q_pre = reach(toward_base(cube_m, 0.03, 0.05), q_seed)
    q_grasp = reach(cube_m, q_pre)
    q_lift = reach(cube_m + [0, 0, 0.06], q_grasp)
    grasp_pitch = pitch_of(model.frame_pose(q_grasp)[:3, :3])
    # release point: iterate, since the pitch (hence the tilt) depends on where the tool is
    clearance_m = 0.002
    release_m = goal_m + np.array([0.0, 0.0, h + clearance_m])
    q_place = reach(release_m, q_lift)
    for _ in range(5):
        tilt = pitch_of(model.frame_pose(q_place)[:3, :3]) - grasp_pitch
        shift = h * (1.0 - np.cos(tilt) + np.sin(tilt))
        height = h * (np.cos(tilt) + np.sin(tilt)) + clearance_m   # lowest edge just above the table
        release_m = goal_m + shift * radial + np.array([0.0, 0.0, height])
        q_place = reach(release_m, q_place)
    q_above = reach(release_m + [0, 0, 0.07], q_place)   # carried in over the target; left straight up
    return [
        JointTarget(tuple(q_pre), False, 1.0, 1.5),      # reach the approach pose
        JointTarget(tuple(q_grasp), False, 1.5, 0.8),    # slide the open fingers around the cube
        JointTarget(tuple(q_grasp), True, 0.4, 0.8),     # pinch: the gripper closes on the cube
        JointTarget(tuple(q_lift), True, 1.0, 0.3),
        JointTarget(tuple(q_above), True, 1.8, 0.3),
        JointTarget(tuple(q_place), True, 1.0, 0.8),
        JointTarget(tuple(q_place), False, 0.4, 0.8),    # release
        JointTarget(tuple(q_above), False, 1.0, 0.3),    # straight up, clear of the cube
        JointTarget(tuple(q_above), False, 0.4, 0.8, active=False),  # fist: control off
    ]


def seed_b_pick_and_place_targets() -> list[JointTarget]:
    """Joint poses of a pick-and-place in the Seed-B scene (cube on the platform → destination),
    the same act the validation records."""
    return pick_and_place_targets(load_profile("px100"), load_scene("seed_b"))


@dataclass(frozen=True)
class CartesianTarget:
    """One tool pose of a Cartesian pick-and-place: the tool centre in the base frame, gripper
    pointing down as it starts (the demo hand keeps its orientation)."""

    position_m: tuple[float, float, float]
    gripper_closed: bool = False
    move_s: float = 1.0
    hold_s: float = 0.5
    active: bool = True


def cartesian_pick_and_place_targets(scene: Scene, object_name: str = "cube", approach_up_m: float = 0.10,
                                     carry_up_m: float = 0.10, release_gap_m: float = 0.003) -> list[CartesianTarget]:
    """Seed B's pick-and-place for a top-down parallel gripper, in Cartesian space.

    Above the object, straight down until the tool centre is at the object's centre (the pads
    close on two side faces), pinch, straight up, across to above the target, down until the
    object's lower face is ``release_gap_m`` above the table, release, straight up.
    """
    obj = scene.get(object_name)
    target = scene.target
    if target is None:
        raise ValueError(f"scene '{scene.name}' has no target")
    c = np.asarray(obj.position_m, dtype=float)
    h = 0.5 * float(obj.size_m[2])
    goal = np.array([target.position_m[0], target.position_m[1], h + release_gap_m])

    def p(v: FloatArray) -> tuple[float, float, float]:
        return float(v[0]), float(v[1]), float(v[2])

    up_obj = c + [0.0, 0.0, approach_up_m]
    up_goal = goal + [0.0, 0.0, carry_up_m]
    return [
        CartesianTarget(p(up_obj), False, 2.0, 1.0),     # over the object, fingers open
        CartesianTarget(p(c), False, 1.5, 1.5),          # straight down around it; settle
        CartesianTarget(p(c), True, 0.4, 1.0),           # pinch: the gripper closes on it
        CartesianTarget(p(up_obj), True, 1.2, 0.3),      # lift
        CartesianTarget(p(up_goal), True, 2.0, 0.5),     # across, over the target
        CartesianTarget(p(goal), True, 1.2, 1.2),        # set it down; settle
        CartesianTarget(p(goal), False, 0.4, 1.0),       # release
        CartesianTarget(p(up_goal), False, 1.0, 0.5),    # straight up, clear of it
        CartesianTarget(p(up_goal), False, 0.4, 0.8, active=False),   # fist: control off
    ]
