"""Arm backends behind one Device interface. Backends are imported only when chosen."""

from __future__ import annotations

from typing import Any

from handteach.devices.base import CommandReport, Device, DeviceError, DeviceState
from handteach.robot.profile import RobotProfile

DEVICE_KINDS = ("sim", "null", "ros")


def make_device(kind: str, profile: RobotProfile, **options: Any) -> Device:
    """Build a device by kind name: 'sim' (PyBullet), 'null' (no arm), 'ros' (an arm over ROS 1:
    options master_uri, robot_name)."""
    if kind == "sim":
        from handteach.devices.sim import SimDevice

        return SimDevice(profile, **options)
    if kind == "ros":
        from handteach.devices.ros.device import RosDevice

        return RosDevice(profile, **options)
    if kind == "null":
        from handteach.devices.null import NullDevice

        return NullDevice(profile)
    raise ValueError(f"unknown device '{kind}' (choose from {', '.join(DEVICE_KINDS)})")


__all__ = ["CommandReport", "Device", "DeviceError", "DeviceState", "make_device", "DEVICE_KINDS"]
