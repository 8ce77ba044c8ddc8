"""Bring the tool's pitch (its approach axis against the horizontal) to a target (the PX100).

A 4-joint arm (waist + three pitch joints) can place its tool at a position with one
pitch angle but cannot roll or yaw it independently, so it gets this 1-D task instead of
a full orientation task.
"""

from __future__ import annotations

import math

import numpy as np

from handteach.mapping.retarget.state import KinematicState
from handteach.mapping.retarget.task import FloatArray, Task
from handteach.robot.kinematics import pitch_of

_Z = np.array([0.0, 0.0, 1.0])


class ToolPitchTask(Task):
    """r = pitch(q) - pitch_target (wrapped); dr/dq = n^T J_angular with n = z x a / |z x a|.

    ``approach_axis`` is the tool axis that points out of the gripper (x for the PX100,
    z for the Panda's grasp frame).
    """

    dim = 1

    def __init__(self, frame: str, approach_axis: int = 0, cost: float = 1.0, gain: float = 1.0,
                 lm_damping: float = 0.0) -> None:
        super().__init__(cost, gain, lm_damping)
        self.frame = frame
        self.approach_axis = approach_axis
        self.target_rad = 0.0

    def set_target(self, pitch_rad: float) -> None:
        if not np.isfinite(pitch_rad):
            raise ValueError(f"target pitch must be finite, got {pitch_rad}")
        self.target_rad = float(np.clip(pitch_rad, -0.5 * np.pi, 0.5 * np.pi))

    def residual(self, state: KinematicState) -> FloatArray:
        R = state.frame_rotation(state.frame_id(self.frame))
        return np.array([pitch_of(R, self.approach_axis) - self.target_rad])

    def jacobian(self, state: KinematicState) -> FloatArray:
        R = state.frame_rotation(state.frame_id(self.frame))
        a = R[:, self.approach_axis]
        n = np.cross(_Z, a)
        norm = float(np.linalg.norm(n))
        if norm < 1e-9:
            # pointing straight up/down: pitch is at its extreme, any horizontal axis
            # perpendicular to the gripper's other axes tilts it; use the tool's next axis
            n = R[:, (self.approach_axis + 1) % 3]
            norm = float(np.linalg.norm(n))
        J_angular = state.frame_jacobian(state.frame_id(self.frame))[3:]
        return np.asarray(((n / norm) @ J_angular)[None, :])

    def fill(self, state: KinematicState, WJ_out: FloatArray, Wr_out: FloatArray) -> None:
        """As residual/jacobian, in scalar arithmetic (z x a = (-a_y, a_x, 0))."""
        fid = state.frame_id(self.frame)
        R = state.frame_rotation(fid)
        ax, ay, az = R[:, self.approach_axis].tolist()
        h = math.hypot(ax, ay)
        w = float(self.cost[0])
        if h > 1e-9:
            n = np.array([-ay * w / h, ax * w / h, 0.0])
        else:
            other = R[:, (self.approach_axis + 1) % 3]
            n = other * (w / float(np.linalg.norm(other)))
        np.matmul(n, state.frame_jacobian(fid)[3:], out=WJ_out[0])
        Wr_out[0] = w * (math.atan2(-az, h) - self.target_rad)
