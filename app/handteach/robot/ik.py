"""Damped least-squares inverse kinematics for planning poses (scripts, scenes, tests).

Live retargeting uses the QP in :mod:`handteach.mapping.retarget`; this is the small
offline solver used to find, e.g., the joint pose that puts the fingers around a cube.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from handteach.robot.kinematics import RobotModel, pitch_of

FloatArray = NDArray[np.float64]


def solve_ik(
    model: RobotModel,
    target_position_m: FloatArray,
    q_start_rad: FloatArray,
    pitch_rad: float | None = None,
    frame: str | None = None,
    iterations: int = 200,
    damping: float = 1e-4,
) -> tuple[FloatArray, float]:
    """Joint pose that brings the frame to a position (and tool pitch); returns (q, error [m])."""
    q = np.clip(np.asarray(q_start_rad, dtype=float).copy(), model.lower_rad, model.upper_rad)
    target = np.asarray(target_position_m, dtype=float)
    error_m = np.inf
    for _ in range(iterations):
        T = model.frame_pose(q, frame)
        J = model.frame_jacobian(q, frame)
        residual = [target - T[:3, 3]]
        rows = [J[:3]]
        if pitch_rad is not None:
            # pitch about the tool's horizontal axis perpendicular to the approach direction
            x = T[:3, 0]
            axis = np.cross(np.array([0.0, 0.0, 1.0]), x)
            axis = axis / (np.linalg.norm(axis) + 1e-12)
            residual.append(np.array([0.1 * (pitch_rad - pitch_of(T[:3, :3]))]))
            rows.append(0.1 * (axis @ J[3:])[None, :])
        r = np.concatenate(residual)
        A = np.vstack(rows)
        error_m = float(np.linalg.norm(r[:3]))
        if np.linalg.norm(r) < 1e-7:
            break
        dq = A.T @ np.linalg.solve(A @ A.T + damping * np.eye(A.shape[0]), r)
        q = np.clip(q + dq, model.lower_rad, model.upper_rad)
    return q, error_m


def rotation_error(R_target: FloatArray, R_now: FloatArray) -> FloatArray:
    """The rotation vector [rad] that turns R_now into R_target, in the base frame (log map)."""
    R = np.asarray(R_target, dtype=float) @ np.asarray(R_now, dtype=float).T
    cos_angle = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    angle = float(np.arccos(cos_angle))
    axis_sin = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    if angle < 1e-9:
        return np.asarray(axis_sin)
    if np.pi - angle < 1e-6:
        # half a turn: the axis from the symmetric part
        values, vectors = np.linalg.eigh((R + R.T) / 2.0)
        return np.asarray(vectors[:, int(np.argmax(values))] * angle)
    return np.asarray(axis_sin * (angle / np.sin(angle)))


def solve_pose_ik(
    model: RobotModel,
    T_target_to_base: FloatArray,
    q_start_rad: FloatArray,
    frame: str | None = None,
    iterations: int = 100,
    damping: float = 1e-4,
    rotation_weight_m: float = 0.1,
) -> tuple[FloatArray, float, float]:
    """Joint pose that brings the frame to a full pose (a 6-joint-or-more arm); damped least squares
    on position and rotation (the rotation weighed as rotation_weight_m metres per radian), within
    the joint limits. Returns (q, position error [m], rotation error [rad])."""
    q = np.clip(np.asarray(q_start_rad, dtype=float).copy(), model.lower_rad, model.upper_rad)
    T_goal = np.asarray(T_target_to_base, dtype=float)
    position_error = rotation_error_rad = np.inf
    for _ in range(iterations):
        T = model.frame_pose(q, frame)
        dp = T_goal[:3, 3] - T[:3, 3]
        dr = rotation_error(T_goal[:3, :3], T[:3, :3])
        position_error, rotation_error_rad = float(np.linalg.norm(dp)), float(np.linalg.norm(dr))
        if position_error < 1e-6 and rotation_error_rad < 1e-5:
            break
        J = model.frame_jacobian(q, frame)
        A = np.vstack([J[:3], rotation_weight_m * J[3:]])
        r = np.concatenate([dp, rotation_weight_m * dr])
        dq = A.T @ np.linalg.solve(A @ A.T + damping * np.eye(6), r)
        q = np.clip(q + dq, model.lower_rad, model.upper_rad)
    T = model.frame_pose(q, frame)
    return (q, float(np.linalg.norm(T_goal[:3, 3] - T[:3, 3])),
            float(np.linalg.norm(rotation_error(T_goal[:3, :3], T[:3, :3]))))
