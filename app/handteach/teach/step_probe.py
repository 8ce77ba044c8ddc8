"""What the arm and its scene were doing when a recorded command left: measured joints,
gripper opening, movable objects' poses. Recorded beside each step so an export can show
what happened (a scene video rendered from the recorded states) without re-running physics."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from handteach.devices.base import Device, FloatArray
from handteach.teach.demonstration import ObjectPose


@dataclass(frozen=True)
class StepContext:
    measured_q_rad: FloatArray | None = None
    gripper_width_m: float | None = None
    objects: dict[str, ObjectPose] = field(default_factory=dict)


StepProbe = Callable[[], StepContext]


def device_probe(device: Device) -> StepProbe:
    """A probe reading the device's state and the poses of the objects it can see."""

    def probe() -> StepContext:
        state = device.state()
        objects = {name: ObjectPose(np.asarray(pos, dtype=float), np.asarray(quat, dtype=float))
                   for name, (pos, quat) in device.movable_object_poses().items()}
        width = float(state.gripper_width_m) if np.isfinite(state.gripper_width_m) else None
        q = np.asarray(state.q_rad, dtype=float)
        return StepContext(q.copy() if np.all(np.isfinite(q)) else None, width, objects)

    return probe
