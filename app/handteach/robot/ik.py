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
