"""A demonstration carried onto another arm: its end effector's path, relative to the part and the
destination, set into the other arm's scene and solved with that arm's own inverse kinematics.

The two scenes' part → destination layouts define a similarity of the table plane (a shift, a turn
about the vertical and a scale) that takes the one onto the other; every point of the path goes
through it (heights unchanged), so the grasp lands on the other scene's part and the release on
its destination, the transport scaled where the two layouts differ in size. The gripper keeps
the other arm's own way of grasping: a 6+ joint arm top-down (its home pose's orientation), turned
to square up with the part by the least turn its symmetry allows; a 4-joint arm the recorded
position with the pitch its own grasp of that part takes. The result is an ordinary demonstration
of the other arm in its scene, which the adapted replay then moves with the parts as any other.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from handteach.robot.ik import solve_pose_ik
from handteach.robot.kinematics import RobotModel
from handteach.robot.object_pose import matrix_from_quaternion
from handteach.robot.pick_place import solve_wrist_fixed
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene
from handteach.teach.adapt import (
    AdaptError,
    AdaptOptions,
    Segments,
    find_segments,
    poses_then,
    rotation_about_z,
    segment_share,
    smallest_turn,
)
from handteach.teach.demonstration import Demonstration, DemoStep, FloatArray, ObjectPose
from handteach.vision.markers import quaternion_xyzw

# a mapped pose the other arm misses by more than this is out of its reach
MAX_REACH_ERROR_M = 0.004
MAX_ROTATION_ERROR_RAD = 0.05


@dataclass(frozen=True)
class PlaneSimilarity:
    """p → scale · R(turn) · (p − from_origin) + to_origin in the table plane; heights kept."""

    from_origin_m: FloatArray
    to_origin_m: FloatArray
    turn_rad: float
    scale: float

    @classmethod
    def between(cls, part_a: FloatArray, target_a: FloatArray, part_b: FloatArray,
                target_b: FloatArray) -> PlaneSimilarity:
        """The similarity taking part_a to part_b and target_a to target_b (their xy)."""
        va, vb = np.asarray(target_a[:2]) - part_a[:2], np.asarray(target_b[:2]) - part_b[:2]
        la, lb = float(np.linalg.norm(va)), float(np.linalg.norm(vb))
        if la < 1e-6 or lb < 1e-6:
            return cls(np.asarray(part_a[:2], dtype=float), np.asarray(part_b[:2], dtype=float), 0.0, 1.0)
        turn = float(np.arctan2(vb[1], vb[0]) - np.arctan2(va[1], va[0]))
        return cls(np.asarray(part_a[:2], dtype=float), np.asarray(part_b[:2], dtype=float), turn, lb / la)

    def point(self, p: FloatArray) -> FloatArray:
        c, s = np.cos(self.turn_rad), np.sin(self.turn_rad)
        d = (np.asarray(p[:2], dtype=float) - self.from_origin_m) * self.scale
        xy = self.to_origin_m + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
        return np.array([xy[0], xy[1], float(p[2])])

    def pose(self, pose: ObjectPose) -> ObjectPose:
        turned = rotation_about_z(self.turn_rad) @ matrix_from_quaternion(pose.quaternion_xyzw)
        return ObjectPose(self.point(pose.position_m), quaternion_xyzw(turned))


def _carried_part_path(demo: Demonstration, model: RobotModel, segments: Segments,
                       lift_share: float = 0.2) -> FloatArray:
    """Where the other arm's tool centre goes at each step: the source's tool up to the grasp; while
    carried, where the source's part went (a centred grasp holds the part at the tool centre; the
    source's fingers may have held it off centre), blended in over the first lift_share of the
    carry; after the release, the source's tool moved by the part's offset at the release. A
    recording without the part's poses: the source's tool throughout."""
    steps = demo.steps
    tool = np.array([model.frame_position(s.q_rad) for s in steps])
    name, g = segments.object_name, segments.grasp_index
    r = segments.release_index if segments.release_index is not None else len(steps) - 1
    if not all(name in s.objects for s in steps[g:r + 1]):
        return tool
    path = tool.copy()
    t_grasp, t_release = steps[g].t_s, steps[r].t_s
    # the part's last move after it was let go (it dropped and slid): what the source achieved is
    # where it came to rest, so the other arm sets it down that much further on, blended in over
    # the carry as the adapted replay blends in the destination's move
    settled_m = np.asarray(steps[-1].objects[name].position_m) - np.asarray(steps[r].objects[name].position_m)
    settled_m[2] = 0.0
    for k in range(g + 1, r + 1):
        w = segment_share(steps[k].t_s, t_grasp, t_release, 0.0, lift_share)
        path[k] = ((1 - w) * tool[k] + w * np.asarray(steps[k].objects[name].position_m)
                   + segment_share(steps[k].t_s, t_grasp, t_release, 0.2, 0.7) * settled_m)
    offset = np.asarray(steps[r].objects[name].position_m) - tool[r] + settled_m
    path[r + 1:] = tool[r + 1:] + offset
    return path


def carry_onto_arm(demo: Demonstration, source_profile: RobotProfile, source_scene: Scene,
                   profile: RobotProfile, scene: Scene) -> Demonstration:
    """demo (made on source_profile in source_scene) as a demonstration of profile in scene.
    AdaptError names the step the other arm cannot reach."""
    source_model, model = RobotModel(source_profile), RobotModel(profile)
    segments = find_segments(demo, source_model, source_scene)
    if source_scene.target is None or scene.target is None:
        raise AdaptError("carrying a demonstration onto another arm needs a destination in both scenes")
    then = poses_then(demo, segments, source_scene)
    part_a = then[segments.object_name].position_m
    target_a = np.asarray(source_scene.target.position_m, dtype=float)
    part_b_obj = scene.get(segments.object_name) if segments.object_name in {o.name for o in scene.objects} else None
    if part_b_obj is None:
        raise AdaptError(f"scene '{scene.name}' has no '{segments.object_name}' to carry the demonstration onto")
    part_b = np.asarray(part_b_obj.position_m, dtype=float)
    similarity = PlaneSimilarity.between(part_a, target_a, part_b, np.asarray(scene.target.position_m, dtype=float))
    turns_gripper = profile.dof >= 6
    if turns_gripper:
        R_home = model.frame_pose(profile.home_rad)[:3, :3]
        home_yaw = float(np.arctan2(R_home[1, 0], R_home[0, 0]))
        squared_up = smallest_turn(part_b_obj.yaw_rad - home_yaw, AdaptOptions().box_symmetry_rad)
        grasp_R = rotation_about_z(squared_up) @ R_home
    else:
        grasp_R = np.eye(3)
    seed = np.asarray(profile.home_rad, dtype=float).copy()
    carried_path = _carried_part_path(demo, source_model, segments)
    solved: list[tuple[FloatArray, str | None]] = []     # each step's joints, and why it is out of reach
    for k, step in enumerate(demo.steps):
        p = similarity.point(carried_path[k])
        why = None
        if turns_gripper:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = grasp_R, p
            q, reach_error, rotation_error = solve_pose_ik(model, T, seed)
            if rotation_error > MAX_ROTATION_ERROR_RAD:
                why = (f"step {k} at {step.t_s:.2f} s: {profile.display_name} cannot hold its grasp orientation "
                       f"there ({np.degrees(rotation_error):.1f}° off)")
        else:
            # a 4-joint arm grasps as Seed B taught it: the wrist straight, the waist sets the heading
            q, reach_error = solve_wrist_fixed(model, p, seed)
        if why is None and reach_error > MAX_REACH_ERROR_M:
            why = (f"step {k} at {step.t_s:.2f} s: {profile.display_name} cannot reach "
                   f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m ({reach_error * 1000:.0f} mm short)")
        solved.append((np.asarray(q, dtype=float), why))
        seed = q
    # the other arm starts and ends where its own reach begins (its start pose is its own): steps out
    # of reach before the first reachable one and after the last are left to its approach; from the
    # grasp to the release every step must be reached
    reachable = [k for k, (_, why) in enumerate(solved) if why is None]
    release = segments.release_index if segments.release_index is not None else len(solved) - 1
    if not reachable or reachable[0] > segments.grasp_index or reachable[-1] < release:
        first_bad = next(why for _, why in solved if why is not None)
        raise AdaptError(first_bad or "out of reach")
    inside = range(reachable[0], reachable[-1] + 1)
    gap = next((solved[k][1] for k in inside if solved[k][1] is not None), None)
    if gap is not None:
        raise AdaptError(gap)
    steps = [DemoStep(demo.steps[k].t_s, solved[k][0], demo.steps[k].gripper_closed,
                      objects={name: similarity.pose(pose) for name, pose in demo.steps[k].objects.items()},
                      mode=demo.steps[k].mode, grasp_margin=demo.steps[k].grasp_margin) for k in inside]
    info = replace(demo.info, robot=profile.name, joint_names=profile.arm_joints, scene=scene.name,
                   provenance={**demo.info.provenance, "carried_from_robot": source_profile.name,
                               "carried_from_scene": source_scene.name})
    return Demonstration(info, steps)


__all__ = ["PlaneSimilarity", "carry_onto_arm"]
