"""What the gripper holds: the object's mass properties and the two fingertip contacts."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handteach.mapping.retarget.grasp_wrench import Contact, FloatArray, GraspError, soft_finger_torsion_m
from handteach.robot.profile import GripperProfile


def box_inertia_kg_m2(mass_kg: float, size_m: FloatArray) -> FloatArray:
    """A solid box's inertia about its centre, along its edges."""
    x, y, z = (float(s) for s in np.asarray(size_m, dtype=float).reshape(3))
    return mass_kg / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])


@dataclass(frozen=True)
class HeldObject:
    """A rigidly grasped object, everything in the end-effector frame.

    The grasp-wrench constraint keeps the force and torque this object needs (gravity, its
    acceleration, its rotation) inside what the two contacts can resist.
    """

    mass_kg: float
    inertia_kg_m2: FloatArray            # 3x3 about the COM, EE axes
    com_m: FloatArray                    # COM offset from the EE origin [m], EE axes
    contacts: tuple[Contact, ...]        # where the fingertips touch, normals into the object
    mu: float                            # Coulomb coefficient of the pads on the object
    torsion_m: float                     # gamma [m] of the soft-finger torsion |m_n| <= gamma f_n
    max_force_n: float                   # normal force per finger [N] (the gripper profile's)
    name: str = ""

    def __post_init__(self) -> None:
        for label, value in (("mass_kg", self.mass_kg), ("mu", self.mu), ("torsion_m", self.torsion_m),
                             ("max_force_n", self.max_force_n)):
            if not (math.isfinite(value) and value >= 0.0):
                raise GraspError(f"held object {label} must be a finite number >= 0, got {value}")
        if self.mass_kg <= 0.0:
            raise GraspError(f"held object mass_kg must be > 0, got {self.mass_kg}")
        inertia = np.asarray(self.inertia_kg_m2, dtype=float)
        if inertia.shape != (3, 3) or not np.isfinite(inertia).all():
            raise GraspError(f"held object inertia must be a finite 3x3 matrix, got {inertia.tolist()}")
        com = np.asarray(self.com_m, dtype=float)
        if com.shape != (3,) or not np.isfinite(com).all():
            raise GraspError(f"held object COM must be a finite 3-vector, got {com.tolist()}")
        if len(self.contacts) < 1:
            raise GraspError("a held object needs at least one contact")

    @classmethod
    def between_fingers(cls, mass_kg: float, inertia_kg_m2: FloatArray, com_m: FloatArray, width_m: float,
                        mu: float, max_force_n: float, torsion_m: float | None = None,
                        pad_radius_m: float = 0.005, grip_axis: int = 1,
                        centre_m: FloatArray | None = None, name: str = "") -> HeldObject:
        """Two opposed fingertips ``width_m`` apart along the EE's ``grip_axis`` (y for both arms)."""
        if not (math.isfinite(width_m) and width_m > 0.0):
            raise GraspError(f"grip width must be > 0 m, got {width_m}")
        if grip_axis not in (0, 1, 2):
            raise GraspError(f"grip axis must be 0, 1 or 2, got {grip_axis}")
        gamma = soft_finger_torsion_m(mu, pad_radius_m) if torsion_m is None else float(torsion_m)
        centre = np.zeros(3) if centre_m is None else np.asarray(centre_m, dtype=float).reshape(3)
        axis = np.zeros(3)
        axis[grip_axis] = 1.0
        contacts = tuple(
            Contact(position_m=centre + side * 0.5 * width_m * axis, normal=-side * axis, mu=float(mu),
                    torsion_m=gamma, max_force_n=float(max_force_n))
            for side in (1.0, -1.0))
        return cls(mass_kg=float(mass_kg), inertia_kg_m2=np.asarray(inertia_kg_m2, dtype=float),
                   com_m=np.asarray(com_m, dtype=float).reshape(3), contacts=contacts, mu=float(mu),
                   torsion_m=gamma, max_force_n=float(max_force_n), name=name)

    @classmethod
    def from_gripper(cls, gripper: GripperProfile, mass_kg: float, size_m: FloatArray, com_m: FloatArray,
                     width_m: float, mu: float, torsion_m: float | None = None, name: str = "") -> HeldObject:
        """A box of ``size_m`` held with the profile's finger force."""
        return cls.between_fingers(mass_kg, box_inertia_kg_m2(mass_kg, size_m), com_m, width_m, mu,
                                   gripper.force_n, torsion_m=torsion_m, name=name)
