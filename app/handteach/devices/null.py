"""A device that is no arm: it accepts and checks commands and moves nothing.

Lets the tracking and teaching pipeline run where no arm (real or simulated) is wanted.
The reported state jumps straight to the last accepted target.
"""

from __future__ import annotations

import time

import numpy as np

from handteach.devices.base import CommandReport, Device, DeviceError, DeviceState, FloatArray, check_target
from handteach.robot.profile import RobotProfile


class NullDevice(Device):
    tracks_motion = False     # it is at its target the moment it is told

    def __init__(self, profile: RobotProfile) -> None:
        super().__init__(profile)
        self._connected = False
        self._q = profile.sleep_rad.copy()
        self._gripper_width_m = profile.gripper.open_width_m

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    @property
    def connected(self) -> bool:
        return self._connected

    def state(self) -> DeviceState:
        return DeviceState(
            self._q.copy(), np.zeros(self.profile.dof), self._gripper_width_m, self._connected, False, time.monotonic()
        )

    def move_to(self, q_rad: FloatArray, moving_time_s: float = 2.0, blocking: bool = True) -> CommandReport:
        if not self._connected:
            raise DeviceError("null device is not connected")
        target, clipped, refused = check_target(self.profile, q_rad)
        if target is None:
            return CommandReport(np.asarray(q_rad, dtype=float), None, moving_time_s, refused_reason=refused)
        self._q = target
        return CommandReport(np.asarray(q_rad, dtype=float), target, moving_time_s, clipped)

    def set_gripper(self, width_m: float, blocking: bool = False) -> float:
        g = self.profile.gripper
        self._gripper_width_m = float(np.clip(width_m, g.closed_width_m, g.open_width_m))
        return self._gripper_width_m

    def stop(self) -> None:
        pass
