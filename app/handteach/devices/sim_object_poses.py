"""The simulator as an object pose source: every scene object where its body is now."""

from __future__ import annotations

import time

from handteach.devices.base import Device
from handteach.robot.object_pose import ObjectPoseReading


class SimObjectPoses:
    """Reads each scene object's body pose from a simulated arm's world (exact, always fresh)."""

    name = "the simulator"

    def __init__(self, device: Device) -> None:
        self.device = device

    def poses(self) -> dict[str, ObjectPoseReading]:
        reader = getattr(self.device, "object_pose", None)
        scene = getattr(self.device, "scene", None)
        if reader is None or scene is None or not self.device.connected:
            return {}
        stamp = self.now_s()
        readings: dict[str, ObjectPoseReading] = {}
        for obj in scene.objects:
            try:
                position, quaternion = reader(obj.name)
            except Exception:
                continue   # a body the backend cannot read is not seen
            readings[obj.name] = ObjectPoseReading(position, quaternion, stamp, source="sim")
        return readings

    def now_s(self) -> float:
        return time.monotonic()
