"""Grasp location recommendation (Seed A's approach stage) and the feasibility F(q).

Candidates are antipodal finger placements on a box: two contact points on opposite faces,
facing each other along the face normal, sampled over each face pair the gripper can span.
They are ranked by how close the operator's thumb and index fingertips (mapped into the
workspace) are to the two contacts, either way round.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from handteach.robot.kinematics import RobotModel
from handteach.robot.scene import Scene, SceneObject

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GraspCandidate:
    object_name: str
    contact_a_m: FloatArray           # (3,) on one face, base frame [m]
    contact_b_m: FloatArray           # (3,) on the opposite face
    closing_axis: FloatArray          # (3,) unit, from a to b (the face normal pair)
    width_m: float                    # |b - a|: the gripper opening it needs

    @property
    def center_m(self) -> FloatArray:
        return 0.5 * (self.contact_a_m + self.contact_b_m)


@dataclass(frozen=True)
class GraspRecommendation:
    candidate: GraspCandidate
    score: float                      # 1 when the fingertips sit on the contacts, → 0 far away
    distance_m: float                 # RMS fingertip-to-contact distance of the best assignment


def box_candidates(obj: SceneObject, max_width_m: float, samples_per_edge: int = 3,
                   inset_fraction: float = 0.25) -> list[GraspCandidate]:
    """Antipodal contact pairs on the box's opposite faces that a gripper opening to
    ``max_width_m`` can span; contacts on a grid over each face, kept away from its edges."""
    T = obj.pose()
    R, c = T[:3, :3], T[:3, 3]
    half = obj.half_extents_m
    candidates: list[GraspCandidate] = []
    ticks = np.linspace(-1.0, 1.0, samples_per_edge) * (1.0 - inset_fraction) if samples_per_edge > 1 \
        else np.zeros(1)
    for axis in range(3):
        width = 2.0 * float(half[axis])
        if width > max_width_m:
            continue
        u, v = [k for k in range(3) if k != axis]
        for su in ticks:
            for sv in ticks:
                offset = np.zeros(3)
                offset[u] = su * half[u]
                offset[v] = sv * half[v]
                a_local, b_local = offset.copy(), offset.copy()
                a_local[axis] = half[axis]
                b_local[axis] = -half[axis]
                a, b = c + R @ a_local, c + R @ b_local
                candidates.append(GraspCandidate(obj.name, a, b, (b - a) / width, width))
    return candidates


def rank_candidates(candidates: list[GraspCandidate], thumb_m: FloatArray, index_m: FloatArray,
                    length_scale_m: float = 0.05) -> list[GraspRecommendation]:
    """Candidates by descending score exp(-(d / length_scale)^2), d the RMS distance of the
    fingertips to the contacts (thumb on a and index on b, or the other way round)."""
    thumb = np.asarray(thumb_m, dtype=float)
    index = np.asarray(index_m, dtype=float)
    if not (np.all(np.isfinite(thumb)) and np.all(np.isfinite(index))):
        raise ValueError("fingertip positions must be finite")
    if not candidates:
        return []
    A = np.array([cand.contact_a_m for cand in candidates])
    B = np.array([cand.contact_b_m for cand in candidates])
    straight = np.sum((A - thumb) ** 2, axis=1) + np.sum((B - index) ** 2, axis=1)
    swapped = np.sum((B - thumb) ** 2, axis=1) + np.sum((A - index) ** 2, axis=1)
    d = np.sqrt(0.5 * np.minimum(straight, swapped))
    order = np.argsort(d, kind="stable")
    scores = np.exp(-((d / length_scale_m) ** 2))
    return [GraspRecommendation(candidates[k], float(scores[k]), float(d[k])) for k in order]


class GraspRecommender:
    """Candidates of every graspable object of a scene, ranked against the fingertips."""

    def __init__(self, scene: Scene, max_width_m: float, samples_per_edge: int = 3) -> None:
        self.scene = scene
        self.candidates = [c for obj in scene.graspables
                           for c in box_candidates(obj, max_width_m, samples_per_edge)]

    def recommend(self, thumb_m: FloatArray, index_m: FloatArray) -> GraspRecommendation | None:
        """The top candidate and its score, or None when the scene has nothing to grasp."""
        ranked = rank_candidates(self.candidates, thumb_m, index_m)
        return ranked[0] if ranked else None


def box_signed_distance_m(obj: SceneObject, points_m: FloatArray) -> FloatArray:
    """Signed distance of points (N, 3) to a box's surface: < 0 inside, > 0 outside."""
    T = obj.pose()
    p = (np.atleast_2d(np.asarray(points_m, dtype=float)) - T[:3, 3]) @ T[:3, :3]
    q = np.abs(p) - obj.half_extents_m
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return np.asarray(outside + inside)


def robot_fingertips_m(robot: RobotModel, q_rad: FloatArray, width_m: float) -> FloatArray:
    """(2, 3) pad centres of the two fingers: the tool frame (between the pads) ± width/2
    along its closing axis (y for both the Panda's grasp frame and the PX100's)."""
    T = robot.frame_pose(q_rad)
    y = T[:3, 1]
    centre = T[:3, 3]
    return np.array([centre + 0.5 * width_m * y, centre - 0.5 * width_m * y])


def grasp_feasibility(robot: RobotModel, q_rad: FloatArray, width_m: float, obj: SceneObject,
                      tolerance_m: float = 0.005) -> float:
    """F(q): 1.0 when both robot fingertips lie on the object's surface within the tolerance,
    on opposite sides of it (a squeeze, not two touches on one face); else 0.0."""
    tips = robot_fingertips_m(robot, q_rad, width_m)
    d = box_signed_distance_m(obj, tips)
    if not np.all(np.abs(d) <= tolerance_m):
        return 0.0
    # opposite sides: the object's centre lies between the pads along the closing line
    centre = obj.pose()[:3, 3]
    t = float((centre - tips[0]) @ (tips[1] - tips[0]) / max(float(np.sum((tips[1] - tips[0]) ** 2)), 1e-12))
    return 1.0 if 0.0 < t < 1.0 else 0.0
