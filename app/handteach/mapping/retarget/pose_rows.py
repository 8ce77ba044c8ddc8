"""The rows of a frame's position and orientation (or tool-pitch) tasks, written together.

A full-pose arm's two primary tasks read the same frame's Jacobian and pose; filled one
after the other they cost twice the calls. Here the six weighted rows come from one
product ``T J`` with ``T = diag(w_p I, w_o Jlog3(E)^T)`` and the residual from one
weighting of ``[p - p_target; log3(E)]``: the same values as the two tasks' own ``fill``.
The 4-joint arm's position and pitch rows likewise come from one product (four rows).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from handteach.mapping.retarget.orientation_task import FrameOrientationTask
from handteach.mapping.retarget.pitch_task import ToolPitchTask
from handteach.mapping.retarget.position_task import FramePositionTask
from handteach.mapping.retarget.state import KinematicState
from handteach.mapping.retarget.task import FloatArray, Task

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class FramePoseRows:
    """Fills the rows of a position task and the orientation task after it (same frame).

    The costs are read when this is built, as the solver reads the tasks' gains.
    """

    rows = 6

    def __init__(self, position: FramePositionTask, orientation: FrameOrientationTask) -> None:
        self.position = position
        self.orientation = orientation
        self.frame = position.frame
        w_p, w_o = float(position.cost[0]), float(orientation.cost[0])
        self._w_o = w_o
        self._T = np.zeros((6, 6))
        self._T[:3, :3] = w_p * np.eye(3)
        self._weights = np.array([w_p] * 3 + [w_o] * 3)
        self._r = np.zeros(6)

    @staticmethod
    def pairs(first: Task, second: Task) -> bool:
        """Whether two consecutive row tasks can be filled together."""
        return (isinstance(first, FramePositionTask) and isinstance(second, FrameOrientationTask)
                and first.frame == second.frame and first.cost.size == 1 and second.cost.size == 1)

    def fill(self, state: KinematicState, WJ_out: FloatArray, Wr_out: FloatArray) -> None:
        """Write the 6 weighted rows (position, then orientation) and their residuals."""
        fid = state.frame_id(self.frame)
        data = state.data
        pose = data.oMf[fid]
        E = pose.rotation @ self.orientation.R_target_to_base.T
        T = self._T
        np.multiply(pin.Jlog3(E).T, self._w_o, out=T[3:, 3:])
        # straight from Pinocchio when its joint order is the profile's (the arms shipped)
        J = (pin.getFrameJacobian(state.model, data, fid, _LWA) if state.pinocchio_order
             else state.frame_jacobian(fid))
        np.matmul(T, J, out=WJ_out)
        r = self._r
        np.subtract(pose.translation, self.position.target_m, out=r[:3])
        r[3:] = pin.log3(E)
        np.multiply(r, self._weights, out=Wr_out)


class FramePitchRows:
    """Fills the rows of a position task and the tool-pitch task after it (same frame): the
    4-joint arm's primary tasks, four rows from one product ``T J`` with
    ``T = [[w_p I, 0], [0, w n^T]]`` (n: the pitch axis, see :class:`ToolPitchTask`).
    """

    rows = 4

    def __init__(self, position: FramePositionTask, pitch: ToolPitchTask) -> None:
        self.position = position
        self.pitch = pitch
        self.frame = position.frame
        self._w_p = float(position.cost[0])
        self._w = float(pitch.cost[0])
        self._axis = pitch.approach_axis
        self._T = np.zeros((4, 6))
        self._T[:3, :3] = self._w_p * np.eye(3)

    @staticmethod
    def pairs(first: Task, second: Task) -> bool:
        """Whether two consecutive row tasks can be filled together."""
        return (type(first) is FramePositionTask and type(second) is ToolPitchTask
                and first.frame == second.frame and first.cost.size == 1 and second.cost.size == 1)

    def fill(self, state: KinematicState, WJ_out: FloatArray, Wr_out: FloatArray) -> None:
        """Write the 4 weighted rows (position, then pitch) and their residuals."""
        fid = state.frame_id(self.frame)
        data = state.data
        pose = data.oMf[fid]
        R = pose.rotation
        ax, ay, az = R[:, self._axis].tolist()
        h = math.hypot(ax, ay)
        w = self._w
        T = self._T
        if h > 1e-9:
            T[3, 3:] = (-ay * w / h, ax * w / h, 0.0)      # w (z x a) / |z x a|
        else:
            # pointing straight up or down: the tool's next axis tilts it (as the task does)
            other = R[:, (self._axis + 1) % 3]
            np.multiply(other, w / float(np.linalg.norm(other)), out=T[3, 3:])
        J = (pin.getFrameJacobian(state.model, data, fid, _LWA) if state.pinocchio_order
             else state.frame_jacobian(fid))
        np.matmul(T, J, out=WJ_out)
        np.subtract(pose.translation, self.position.target_m, out=Wr_out[:3])
        Wr_out[:3] *= self._w_p
        Wr_out[3] = w * (math.atan2(-az, h) - self.pitch.target_rad)
