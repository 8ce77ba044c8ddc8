"""Cartesian retargeting: the operator's hand pose onto the arm's end effector through a QP.

Small classes in the manner of pink: tasks return ``(H, c)`` pieces, limits ``(G, h)``
pieces (boxes on the joint step), the collision limit damper rows from exact distances,
and :class:`RetargetSolver` assembles and solves the QP with PIQP each control period.
:class:`Retargeter` is the default problem of an arm; :mod:`.mapping` plugs it into the
live loop as the "cartesian" mapping.
"""

from handteach.mapping.retarget.collision_limit import CollisionLimit
from handteach.mapping.retarget.grasp_limit import GraspWrenchLimit
from handteach.mapping.retarget.grasp_wrench import Contact, GraspError, GraspWrenchSpace, required_wrench
from handteach.mapping.retarget.held_object import HeldObject, box_inertia_kg_m2
from handteach.mapping.retarget.joint_limits import AccelerationLimit, PositionLimit, VelocityLimit
from handteach.mapping.retarget.orientation_task import FrameOrientationTask
from handteach.mapping.retarget.pitch_task import ToolPitchTask
from handteach.mapping.retarget.position_task import FramePositionTask
from handteach.mapping.retarget.posture_task import PostureTask
from handteach.mapping.retarget.retargeter import RetargetConfig, Retargeter
from handteach.mapping.retarget.smoothness_task import SmoothnessTask
from handteach.mapping.retarget.solver import RetargetSolver, SingularityDamping, StepResult

__all__ = [
    "AccelerationLimit", "CollisionLimit", "Contact", "FrameOrientationTask", "FramePositionTask", "GraspError",
    "GraspWrenchLimit", "GraspWrenchSpace", "HeldObject", "PositionLimit", "box_inertia_kg_m2", "required_wrench",
    "PostureTask", "RetargetConfig", "RetargetSolver", "Retargeter", "SingularityDamping", "SmoothnessTask",
    "StepResult", "ToolPitchTask", "VelocityLimit",
]
