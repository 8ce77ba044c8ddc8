"""The default retargeting problem of an arm: which tasks and limits, with which weights."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handteach.mapping.retarget.collision_limit import CollisionLimit
from handteach.mapping.retarget.grasp_limit import GraspWrenchLimit
from handteach.mapping.retarget.held_object import HeldObject
from handteach.mapping.retarget.joint_limits import AccelerationLimit, PositionLimit, VelocityLimit
from handteach.mapping.retarget.limit import Limit
from handteach.mapping.retarget.orientation_task import FrameOrientationTask
from handteach.mapping.retarget.pitch_task import ToolPitchTask
from handteach.mapping.retarget.position_task import FramePositionTask
from handteach.mapping.retarget.posture_task import PostureTask
from handteach.mapping.retarget.smoothness_task import SmoothnessTask
from handteach.mapping.retarget.solver import RetargetSolver, SingularityDamping, StepResult
from handteach.mapping.retarget.task import FloatArray, Task
from handteach.robot.kinematics import RobotModel
from handteach.robot.scene import Scene


def _is_rotation(r0: list[float], r1: list[float], r2: list[float], tol: float = 1e-3) -> bool:
    """Rows of an orthonormal, right-handed 3x3 matrix (to ``tol``)."""
    rows = (r0, r1, r2)
    for m in range(3):
        for k in range(m, 3):
            dot = rows[m][0] * rows[k][0] + rows[m][1] * rows[k][1] + rows[m][2] * rows[k][2]
            if abs(dot - (1.0 if m == k else 0.0)) > tol:
                return False
    (a, b, c), (d, e, f), (g, h, i) = rows
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) > 0.0


@dataclass(frozen=True)
class RetargetConfig:
    position_cost: float = 1.0          # [1/m]: the tracked quantity
    orientation_cost: float = 0.2       # [1/rad]: 1 rad weighs like 20 cm; the hand's angle is noisier
    pitch_cost: float = 0.2             # [1/rad]: the 4-joint arm's single angle
    posture_cost: float = 1e-3          # [1/rad]: only settles redundancy (the Panda's 7th joint)
    smoothness_cost: float = 0.05       # [1/rad]: damps step-to-step changes of velocity
    # Levenberg-Marquardt, mu = lm |W r|^2: far targets (unreachable, a large residual) take
    # cautious steps; without it Gauss-Newton rings between conflicting tasks out there
    lm_damping: float = 0.05
    # [1/s] fraction of the pose error removed per second; below a_max / v_max (about 3.2 for
    # both arms) the arm brakes into a target within its acceleration limits instead of ringing
    # None: remove the whole error each period, as fast as the limits allow (the grasp bench's
    # operator, who means every jerk)
    task_rate_per_s: float | None = 3.0
    margin_rad: float = 0.02            # kept from every joint limit
    dt_s: float = 1.0 / 30.0            # control period: one camera frame
    collision: bool = True
    clearance_m: float = 0.02           # delta between links and scene objects
    # delta between the gripper and the obstacles (None: clearance_m); picking an object off
    # a platform brings the fingers closer to it than the rest of the arm may come
    gripper_clearance_m: float | None = None
    influence_m: float = 0.08           # pairs farther apart than this add no row
    collision_damping_per_s: float = 6.0
    singularity: SingularityDamping = SingularityDamping()
    # while an object is held its required wrench keeps this fraction of the grasp wrench
    # space in reserve: model errors (friction, mass, the acceleration one step ahead) eat into it
    grasp_margin: float = 0.2
    grasp_cone_edges: int = 6           # edges of each linearised friction cone


class Retargeter:
    """End-effector pose targets in, joint commands within limits out, one QP per period.

    Arms with at least 6 joints track all 6 pose coordinates; smaller arms (the 4-joint
    PX100) track position and the tool's pitch.
    """

    def __init__(self, robot: RobotModel, scene: Scene | None = None,
                 config: RetargetConfig | None = None) -> None:
        self.robot = robot
        self.config = cfg = config or RetargetConfig()
        profile = robot.profile
        self.full_pose = robot.dof >= 6
        ee = profile.ee_frame
        self.position_task = FramePositionTask(ee, cfg.position_cost, lm_damping=cfg.lm_damping)
        self.orientation_task: FrameOrientationTask | None = None
        self.pitch_task: ToolPitchTask | None = None
        primary: list[Task] = [self.position_task]
        if self.full_pose:
            self.orientation_task = FrameOrientationTask(ee, cfg.orientation_cost, lm_damping=cfg.lm_damping)
            primary.append(self.orientation_task)
        else:
            self.pitch_task = ToolPitchTask(ee, approach_axis=self.approach_axis, cost=cfg.pitch_cost,
                                            lm_damping=cfg.lm_damping)
            primary.append(self.pitch_task)
        self.posture_task = PostureTask(profile.home_rad, cfg.posture_cost)
        self.smoothness_task = SmoothnessTask(cfg.smoothness_cost)
        tasks: list[Task] = [*primary, self.posture_task, self.smoothness_task]
        limits: list[Limit] = [
            PositionLimit(profile.lower_rad, profile.upper_rad, cfg.margin_rad,
                          braking_rad_s2=profile.acceleration_rad_s2),
            VelocityLimit(profile.velocity_rad_s),
            AccelerationLimit(profile.acceleration_rad_s2),
        ]
        self.collision: CollisionLimit | None = None
        if cfg.collision:
            self.collision = CollisionLimit(robot, scene, cfg.clearance_m, cfg.influence_m,
                                            cfg.collision_damping_per_s)
            if cfg.gripper_clearance_m is not None and scene is not None:
                for obj in scene.obstacles:
                    self.collision.set_clearance(self.collision.gripper_links, obj.name, cfg.gripper_clearance_m)
        self.solver = RetargetSolver(robot, tasks, limits, self.collision, primary, cfg.singularity, cfg.dt_s,
                                     cfg.task_rate_per_s)
        self._grasp_limits: dict[int, GraspWrenchLimit] = {}
        self.reset(profile.sleep_rad)

    @property
    def approach_axis(self) -> int:
        """The end-effector axis that points out of the gripper: z (Panda) or x (Interbotix)."""
        return 2 if self.full_pose else 0

    @property
    def q_rad(self) -> FloatArray:
        return self.solver.q_rad

    def reset(self, q_rad: FloatArray) -> None:
        """Start the command stream at q (at rest) and aim at where the arm already is."""
        self.solver.reset(q_rad)
        self.set_target(self.robot.frame_pose(self.solver.q_rad))

    def ee_pose(self, q_rad: FloatArray | None = None) -> FloatArray:
        return self.robot.frame_pose(self.solver.q_rad if q_rad is None else q_rad)

    def set_target(self, T_target_to_base: FloatArray) -> None:
        """A 4x4 end-effector pose target; NaN/inf raise ValueError and change nothing."""
        T = np.asarray(T_target_to_base, dtype=float)
        # checked with scalar math on one list: numpy's per-call overhead on 3x3 blocks would
        # cost more than the QP's own build (this runs every control step)
        rows = T.tolist() if T.shape == (4, 4) else None
        if rows is None or not math.isfinite(sum(rows[0]) + sum(rows[1]) + sum(rows[2]) + sum(rows[3])):
            raise ValueError(f"target pose must be a finite 4x4 matrix, got {T.tolist()}")
        r0, r1, r2 = rows[0][:3], rows[1][:3], rows[2][:3]
        if not _is_rotation(r0, r1, r2):
            raise ValueError("target pose rotation must be a rotation matrix")
        # validated once here; the tasks take the values as they are (the per-frame path)
        self.position_task.target_m = np.array((rows[0][3], rows[1][3], rows[2][3]))
        if self.orientation_task is not None:
            self.orientation_task.R_target_to_base = np.array((r0, r1, r2))
        if self.pitch_task is not None:
            a = self.approach_axis
            pitch = math.atan2(-r2[a], math.hypot(r0[a], r1[a]))   # = kinematics.pitch_of
            self.pitch_task.target_rad = min(max(pitch, -0.5 * math.pi), 0.5 * math.pi)

    def set_held_object(self, held: HeldObject | None) -> None:
        """Hold an object (the grasp-wrench constraint on) or let go (None: the constraint off).

        A grasp whose contacts span no wrench set (no friction, no torsion) raises
        :class:`~handteach.mapping.retarget.grasp_wrench.GraspError` and changes nothing.
        """
        if held is None:
            self.solver.grasp = None
            self.solver.grasp_margin = None
            return
        cfg = self.config
        cached = self._grasp_limits.get(id(held))
        if cached is None or cached.held is not held:
            cached = GraspWrenchLimit(held, self.robot.profile.ee_frame, cfg.grasp_margin, cfg.grasp_cone_edges)
            # the hull takes a moment: an object picked up again reuses it
            self._grasp_limits = {**dict(list(self._grasp_limits.items())[-7:]), id(held): cached}
        self.solver.grasp = cached

    @property
    def held_object(self) -> HeldObject | None:
        return None if self.solver.grasp is None else self.solver.grasp.held

    @property
    def grasp_margin(self) -> float | None:
        """The GWS margin of the last step (1: no load, 0: about to slip); None when nothing is held."""
        return self.solver.grasp_margin

    def step(self, dt_s: float | None = None) -> StepResult:
        return self.solver.step(dt_s)
