"""The grasp mode machine: APPROACH → GRASP → TRANSPORT → RELEASE → APPROACH, per object.

- APPROACH (σ0): the retargeting QP tracks the operator and keeps its clearance from every
  object; the grasp recommendation (the operator's fingertips against antipodal contacts)
  names the object the operator goes for, and F(q) says whether the fingers are around it.
- GRASP (σ1): the pinch closed while F(q) held: the grasp is fixed in the object's
  coordinates (T_object_in_ee) and the gripper closes with force. Once it had the time to
  close, the grasp is judged: fingers on the object → TRANSPORT, else back to APPROACH.
- TRANSPORT: the object moves with the gripper. The retargeter is given the held object
  (its grasp-wrench-space constraint becomes active, where it has one) and the carried
  object leaves the collision obstacles. An object that stops moving with the gripper
  (it slipped out or lost finger contact) is a failed grasp: back to APPROACH with a reason.
- RELEASE: the pinch opened; once the gripper had the time to open, the object is an
  obstacle again at its new pose, whether or not it landed in the target, then APPROACH.

Qt-free and clocked by its caller (sim time or the frame's capture time), so the live loop,
the headless validation and the tests run the same machine. Whether an object is held is
judged from the device where it can tell (a simulator's finger contacts and object poses,
``GraspSensor``); without one the grasp is taken as rigid.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from handteach.mapping.retarget.held_object import HeldObject, box_inertia_kg_m2
from handteach.robot.grasp import GraspRecommendation, grasp_feasibility
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import GripperProfile
from handteach.robot.scene import Scene, SceneObject

FloatArray = NDArray[np.float64]


class Mode(Enum):
    APPROACH = "approach"
    GRASP = "grasp"
    TRANSPORT = "transport"
    RELEASE = "release"


class GraspSensor(Protocol):
    """What a device can tell about a scene object (the simulator can; a real arm cannot)."""

    def finger_contacts(self, object_name: str) -> int: ...

    def object_pose(self, name: str) -> tuple[FloatArray, FloatArray]: ...

    def state(self) -> Any: ...       # a DeviceState: the measured joints (the arm lags its commands)


@dataclass(frozen=True)
class ModeConfig:
    # F(q): both pads within this of the object's surface (the demo hand and a steady operator
    # reach 5 mm; a tracked hand's jitter needs a little more)
    feasibility_tolerance_m: float = 0.008
    grasp_close_s: float = 0.5        # the gripper's time to close before the grasp is judged
    release_open_s: float = 0.5       # the gripper's time to open before the object is let go
    min_finger_contacts: int = 2      # a squeeze: both fingers on the object
    # the object stopped moving with the gripper: its offset from the fixed grasp [m]
    slip_limit_m: float = 0.02
    lost_contact_updates: int = 5     # no finger on the object for this many updates: dropped


def held_object_for(obj: SceneObject, T_object_in_ee: FloatArray, gripper: GripperProfile) -> HeldObject | None:
    """The carried box as the retargeter's grasp-wrench constraint needs it, in the EE frame:
    its mass, inertia and COM from the grasp fixed in its coordinates, the two pads on the faces
    across the closing axis (y), the scene's friction, the gripper's force. None for an object
    without mass (fixed to the table: nothing to carry)."""
    if not obj.mass_kg > 0.0:
        return None
    R = T_object_in_ee[:3, :3]
    inertia_ee = R @ box_inertia_kg_m2(obj.mass_kg, np.asarray(obj.size_m)) @ R.T
    width_m = float(np.abs(R.T[:, 1]) @ np.asarray(obj.size_m))   # the box's extent along the EE's y
    com = np.asarray(T_object_in_ee[:3, 3], dtype=float)
    # the pads touch where the tool centre is, across the object's centre along y
    return HeldObject.between_fingers(obj.mass_kg, inertia_ee, com, width_m, obj.friction, gripper.force_n,
                                      centre_m=np.array([0.0, com[1], 0.0]), name=obj.name)


@dataclass(frozen=True)
class ModeSnapshot:
    mode: Mode
    time_s: float
    target_object: str | None = None          # the recommended object (APPROACH) or the held one
    recommendation_score: float | None = None
    feasible: bool = False                    # F(q) for the target object, now
    held_object: str | None = None
    grasp_margin: float | None = None         # from the retargeter's GWS constraint, in TRANSPORT
    reason: str = ""                          # why the last transition happened
    placed_in_target: bool | None = None      # after a release: did the object land in the target

    def to_json(self) -> dict[str, Any]:
        return {"mode": self.mode.value, "time_s": self.time_s, "target_object": self.target_object,
                "recommendation_score": self.recommendation_score, "feasible": self.feasible,
                "held_object": self.held_object, "grasp_margin": self.grasp_margin, "reason": self.reason,
                "placed_in_target": self.placed_in_target}


@dataclass(frozen=True)
class ModeTransition:
    time_s: float
    before: Mode
    after: Mode
    object_name: str | None
    reason: str


def _quat_to_matrix(quat_xyzw: FloatArray) -> FloatArray:
    x, y, z, w = (float(v) for v in quat_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_matrix(position_m: FloatArray, quat_xyzw: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = _quat_to_matrix(quat_xyzw)
    T[:3, 3] = np.asarray(position_m, dtype=float)
    return T


class ModeMachine:
    """Follows the operator's grasps; call :meth:`update` once per control step.

    ``retargeter``: the Cartesian mapping's retargeter (its collision obstacles move with
    the objects; ``set_held_object`` is called where it exists). ``sensor``: the device,
    when it can tell finger contacts and object poses.
    """

    def __init__(self, robot: RobotModel, scene: Scene, retargeter: Any | None = None,
                 sensor: GraspSensor | None = None, config: ModeConfig | None = None,
                 on_transition: Callable[[ModeTransition], None] | None = None) -> None:
        self.robot = robot
        self.scene = scene
        self.retargeter = retargeter
        self.sensor = sensor
        self.config = config or ModeConfig()
        self.on_transition = on_transition
        self.transitions: list[ModeTransition] = []
        self._lock = threading.Lock()
        self._objects: dict[str, SceneObject] = {o.name: o for o in scene.graspables}
        self._mode = Mode.APPROACH
        self._since_s = 0.0
        self._target: str | None = None
        self._score: float | None = None
        self._held: str | None = None
        self._T_object_in_ee: FloatArray | None = None
        self._no_contact_updates = 0
        self._reason = ""
        self._placed: bool | None = None
        self._pinch_was_closed = False
        self._snapshot = ModeSnapshot(Mode.APPROACH, 0.0)

    # -- state ----------------------------------------------------------------------------
    @property
    def mode(self) -> Mode:
        return self._mode

    def snapshot(self) -> ModeSnapshot:
        with self._lock:
            return self._snapshot

    def object_pose(self, name: str) -> FloatArray:
        """T_object_to_base as the machine knows it (moved by transport and release)."""
        return self._objects[name].pose()

    def reset(self, time_s: float = 0.0) -> None:
        """Back to APPROACH, nothing held (a new recording, a stopped arm)."""
        with self._lock:
            if self._held is not None:
                self._let_go(self._held, self._objects[self._held].pose())
            self._mode, self._since_s, self._held, self._T_object_in_ee = Mode.APPROACH, time_s, None, None
            self._reason, self._placed = "", None
            self._snapshot = ModeSnapshot(Mode.APPROACH, time_s)

    # -- the step -------------------------------------------------------------------------
    def update(self, q_rad: FloatArray, pinch_closed: bool, time_s: float,
               recommendation: GraspRecommendation | None = None) -> ModeSnapshot:
        """One control step: the arm's commanded joints, the operator's pinch, the time, and the
        grasp recommendation of the operator's fingertips (None: keep the last target)."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self.robot.dof,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint vector must hold {self.robot.dof} finite values, got {q.tolist()}")
        with self._lock:
            T_ee = self.robot.frame_pose(q)
            mode = self._mode
            if mode is Mode.APPROACH:
                if self.sensor is not None:
                    # objects settle, tip over or are pushed: the obstacles follow them
                    for name in self._objects:
                        self._set_pose(name, self._sensed_pose(name))
                self._approach(q, T_ee, pinch_closed, time_s, recommendation)
            elif mode is Mode.GRASP:
                self._grasp(T_ee, pinch_closed, time_s)
            elif mode is Mode.TRANSPORT:
                self._transport(T_ee, pinch_closed, time_s)
            else:
                self._release(T_ee, time_s)
            self._pinch_was_closed = bool(pinch_closed)
            feasible = False
            if self._mode is Mode.APPROACH and self._target is not None:
                feasible = self._feasible(q, self._target)
            self._snapshot = ModeSnapshot(
                self._mode, time_s, self._held or self._target, self._score, feasible, self._held,
                self._grasp_margin() if self._mode is Mode.TRANSPORT else None, self._reason, self._placed)
            return self._snapshot

    # -- per mode --------------------------------------------------------------------------
    def _approach(self, q: FloatArray, T_ee: FloatArray, pinch_closed: bool, time_s: float,
                  recommendation: GraspRecommendation | None) -> None:
        if recommendation is not None and recommendation.candidate.object_name in self._objects:
            self._target = recommendation.candidate.object_name
            self._score = recommendation.score
        elif self._objects:
            # no recommendation (no fingertips, the joint mapping): the object nearest to the tool
            self._score = None
            self._target = min(self._objects, key=lambda n: float(
                np.linalg.norm(self._objects[n].pose()[:3, 3] - T_ee[:3, 3])))
        # a grasp starts where the pinch closes; a pinch held since before does not grasp
        if not pinch_closed or self._pinch_was_closed or self._target is None:
            return
        if not self._feasible(q, self._target):
            # a pinch in the air or beside the object: the gripper closes, nothing is grasped
            self._reason = f"pinch without a grasp: F(q) = 0 for {self._target}"
            return
        self._T_object_in_ee = np.linalg.inv(T_ee) @ self._objects[self._target].pose()
        self._held = self._target
        self._placed = None
        self._enter(Mode.GRASP, time_s, f"F(q) = 1 and pinch closed on {self._target}")

    def _grasp(self, T_ee: FloatArray, pinch_closed: bool, time_s: float) -> None:
        assert self._held is not None
        if not pinch_closed:
            self._fail(time_s, f"pinch opened before the gripper closed on {self._held}")
            return
        if time_s - self._since_s < self.config.grasp_close_s:
            return
        if self.sensor is not None:
            contacts = self.sensor.finger_contacts(self._held)
            if contacts < self.config.min_finger_contacts:
                self._fail(time_s, f"grasp failed: {contacts} finger(s) on {self._held} after closing")
                return
            # the grasp as the fingers actually hold it (closing centres the object)
            T_obj = self._sensed_pose(self._held)
            self._T_object_in_ee = np.linalg.inv(self._measured_ee()) @ T_obj
        self._no_contact_updates = 0
        self._attach(self._held)
        self._enter(Mode.TRANSPORT, time_s, f"{self._held} held")

    def _transport(self, T_ee: FloatArray, pinch_closed: bool, time_s: float) -> None:
        assert self._held is not None and self._T_object_in_ee is not None
        expected = T_ee @ self._T_object_in_ee
        if self.sensor is not None:
            expected = self._measured_ee() @ self._T_object_in_ee
            actual = self._sensed_pose(self._held)
            slip_m = float(np.linalg.norm(actual[:3, 3] - expected[:3, 3]))
            contacts = self.sensor.finger_contacts(self._held)
            self._no_contact_updates = self._no_contact_updates + 1 if contacts == 0 else 0
            if slip_m > self.config.slip_limit_m or self._no_contact_updates >= self.config.lost_contact_updates:
                why = (f"slipped {slip_m * 1000:.0f} mm from the grasp" if slip_m > self.config.slip_limit_m
                       else "no finger touches it")
                self._fail(time_s, f"{self._held} dropped: {why}", actual)
                return
            self._set_pose(self._held, actual)
        else:
            self._set_pose(self._held, expected)
        if not pinch_closed:
            self._enter(Mode.RELEASE, time_s, f"pinch opened: releasing {self._held}")

    def _release(self, T_ee: FloatArray, time_s: float) -> None:
        assert self._held is not None and self._T_object_in_ee is not None
        if time_s - self._since_s < self.config.release_open_s:
            return
        name = self._held
        pose = self._sensed_pose(name) if self.sensor is not None else T_ee @ self._T_object_in_ee
        self._placed = self._in_target(pose)
        self._let_go(name, pose)
        where = "in the target" if self._placed else "outside the target"
        self._enter(Mode.APPROACH, time_s, f"{name} released {where}")

    # -- helpers ---------------------------------------------------------------------------
    def _enter(self, mode: Mode, time_s: float, reason: str) -> None:
        transition = ModeTransition(time_s, self._mode, mode, self._held or self._target, reason)
        self._mode, self._since_s, self._reason = mode, time_s, reason
        self.transitions.append(transition)
        if self.on_transition is not None:
            try:
                self.on_transition(transition)
            except Exception:
                pass  # a listener must not break the control step

    def _fail(self, time_s: float, reason: str, pose: FloatArray | None = None) -> None:
        """A failed grasp: back to APPROACH; the object is an obstacle wherever it is now."""
        assert self._held is not None
        name = self._held
        if pose is None:
            pose = self._sensed_pose(name) if self.sensor is not None else self._objects[name].pose()
        self._enter(Mode.APPROACH, time_s, reason)
        self._let_go(name, pose)

    def _feasible(self, q: FloatArray, name: str) -> bool:
        obj = self._objects[name]
        T_ee = self.robot.frame_pose(q)
        # the opening the grasp needs: the object's extent along the closing axis
        y_obj = obj.pose()[:3, :3].T @ T_ee[:3, 1]
        width = float(np.abs(y_obj) @ np.asarray(obj.size_m))
        return grasp_feasibility(self.robot, q, width, obj, self.config.feasibility_tolerance_m) >= 1.0

    def _measured_ee(self) -> FloatArray:
        assert self.sensor is not None
        return self.robot.frame_pose(np.asarray(self.sensor.state().q_rad, dtype=float))

    def _sensed_pose(self, name: str) -> FloatArray:
        assert self.sensor is not None
        position, quat = self.sensor.object_pose(name)
        return pose_matrix(position, quat)

    def _set_pose(self, name: str, T_object_to_base: FloatArray) -> None:
        obj = self._objects[name]
        R = T_object_to_base[:3, :3]
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        x, y, z = (float(v) for v in T_object_to_base[:3, 3])
        self._objects[name] = dataclasses.replace(obj, position_m=(x, y, z), yaw_rad=yaw)
        collision = getattr(self.retargeter, "collision", None)
        if collision is not None:
            # scene boxes stand upright: the collision model keeps position and yaw
            collision.set_object_pose(name, self._objects[name].pose())

    def _attach(self, name: str) -> None:
        """The carried object leaves the obstacles and goes to the grasp constraint."""
        collision = getattr(self.retargeter, "collision", None)
        if collision is not None:
            for pair in collision.pairs:
                if pair.second == name:
                    collision.set_pair_enabled(pair.first.rsplit("_", 1)[0], name, False)
        setter = getattr(self.retargeter, "set_held_object", None)
        if setter is not None and self._T_object_in_ee is not None:
            setter(held_object_for(self._objects[name], self._T_object_in_ee, self.robot.profile.gripper))

    def _let_go(self, name: str, pose: FloatArray) -> None:
        """The object is an obstacle again at its new pose (the gripper may still reach around it)."""
        self._set_pose(name, pose)
        collision = getattr(self.retargeter, "collision", None)
        if collision is not None:
            for pair in collision.pairs:
                if pair.second == name:
                    collision.set_pair_enabled(pair.first.rsplit("_", 1)[0], name, True)
            collision.set_gripper_may_touch(name, True)
        setter = getattr(self.retargeter, "set_held_object", None)
        if setter is not None:
            setter(None)
        self._held = None
        self._T_object_in_ee = None
        self._target = name

    def _in_target(self, T_object_to_base: FloatArray) -> bool:
        target = self.scene.target
        if target is None:
            return False
        error = float(np.linalg.norm(T_object_to_base[:2, 3] - np.asarray(target.position_m[:2])))
        return error <= self.scene.target_tolerance_m

    def _grasp_margin(self) -> float | None:
        margin = getattr(self.retargeter, "grasp_margin", None)
        return float(margin) if isinstance(margin, int | float) and np.isfinite(margin) else None
