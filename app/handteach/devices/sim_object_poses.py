"""The simulator as an object pose source (every scene object where its body is now), and which
source an arm has."""

from __future__ import annotations

import time

from handteach.devices.base import Device
from handteach.robot.object_pose import ObjectPoseReading, ObjectPoseSource
from handteach.robot.scene import Scene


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


def object_pose_source(device: Device, scene: Scene | None = None) -> ObjectPoseSource | None:
    """Where this arm's backend learns the objects' poses: the simulator's bodies, a real arm's
    perception (its backend's ``object_poses()``: ROS topics), or nowhere (None)."""
    if getattr(device, "simulated", False) and hasattr(device, "object_pose"):
        return SimObjectPoses(device)
    perceived = getattr(device, "object_poses", None)
    if callable(perceived):
        source: ObjectPoseSource | None = perceived(scene)
        return source
    return None
