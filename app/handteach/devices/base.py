"""One interface for every arm backend: simulated, ROS-driven, or none.

Every command goes through :func:`check_target` first, so no backend ever sends a joint
position outside the profile's limits or a NaN; each call returns what was actually sent.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from handteach.devices.arm_control import ArmControl
from handteach.robot.profile import RobotProfile

FloatArray = NDArray[np.float64]


class DeviceError(RuntimeError):
    """The device cannot do what was asked (not connected, lost, faulted)."""


@dataclass(frozen=True)
class DeviceState:
    q_rad: FloatArray
    dq_rad_s: FloatArray
    gripper_width_m: float
    connected: bool
    moving: bool
    time_s: float                 # the device's clock: sim time, or wall time for real arms
    error: str | None = None
    # how late the measured joints are now (since they were measured, on this computer's clock):
    # 0 for a simulator; over ROS the time since the last joint state plus how late it arrived
    age_s: float = 0.0
    # how much later than usual the last joint state arrived (a slow link or relay); 0 for a simulator
    late_s: float = 0.0


@dataclass(frozen=True)
class CommandReport:
    """What a move_to call did with its target."""

    requested_rad: FloatArray
    sent_rad: FloatArray | None   # None: refused, nothing was sent
    moving_time_s: float          # after stretching to the velocity/acceleration limits
    clipped_joints: tuple[str, ...] = ()
    refused_reason: str | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def sent(self) -> bool:
        return self.sent_rad is not None

    @property
    def clipped(self) -> bool:
        return bool(self.clipped_joints)

    def message(self) -> str:
        if self.refused_reason:
            return f"refused: {self.refused_reason}"
        parts = []
        if self.clipped_joints:
            parts.append("clipped to joint limits: " + ", ".join(self.clipped_joints))
        parts.extend(self.notes)
        return "; ".join(parts) or "ok"


def check_target(profile: RobotProfile, q_rad: FloatArray) -> tuple[FloatArray | None, tuple[str, ...], str | None]:
    """Return (target within limits or None, clipped joint names, refusal reason)."""
    q = np.asarray(q_rad, dtype=float).reshape(-1)
    if q.size != profile.dof:
        return None, (), f"target has {q.size} joints, {profile.name} has {profile.dof}"
    if not np.all(np.isfinite(q)):
        bad = [j for j, v in zip(profile.arm_joints, q, strict=True) if not np.isfinite(v)]
        return None, (), "non-finite target for " + ", ".join(bad)
    clipped = profile.clip(q)
    if not np.all(np.isfinite(clipped)):   # never trust limits more than the target
        return None, (), "the robot profile's joint limits are not finite"
    names = tuple(
        j for j, a, b in zip(profile.arm_joints, q, clipped, strict=True) if abs(a - b) > 1e-12
    )
    return clipped, names, None


class Device(ABC):
    """An arm with a gripper. Backends are imported only when chosen (see make_device)."""

    # the state follows the commanded motion over time (False: a device that reports its target
    # at once, which no drift watchdog can judge)
    tracks_motion: bool = True
    # a simulated arm (in this process or another): nothing real moves, so a playback needs no
    # rehearsal before it
    simulated: bool = False

    def __init__(self, profile: RobotProfile) -> None:
        self.profile = profile
        self.arm_control = ArmControl()   # a replay owns the arm; live commands then wait their turn

    @property
    def name(self) -> str:
        return type(self).__name__

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def disconnect(self) -> None: ...

    @property
    @abstractmethod
    def connected(self) -> bool: ...

    @abstractmethod
    def state(self) -> DeviceState: ...

    @abstractmethod
    def move_to(self, q_rad: FloatArray, moving_time_s: float = 2.0, blocking: bool = True) -> CommandReport:
        """Move the arm group to q over moving_time_s (a time-based profile)."""

    @abstractmethod
    def set_gripper(self, width_m: float, blocking: bool = False) -> float:
        """Drive the gripper to an opening [m]; returns the width actually commanded."""

    @abstractmethod
    def stop(self) -> None:
        """Halt now and hold the current position."""

    def open_gripper(self, blocking: bool = False) -> float:
        return self.set_gripper(self.profile.gripper.open_width_m, blocking)

    def close_gripper(self, blocking: bool = False) -> float:
        return self.set_gripper(self.profile.gripper.closed_width_m, blocking)

    @property
    def scene_name(self) -> str:
        """The scene the arm works in, where the backend knows it (the sim); "" otherwise."""
        return ""

    def movable_object_poses(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        """Position [m] and quaternion (x, y, z, w) of each object the arm can move; empty where the
        backend cannot see the objects (a real arm)."""
        return {}

    def arm_contacts(self) -> dict[str, int]:
        """Scene objects touching the arm or gripper now, with their contact counts; empty where the
        backend cannot tell (a real arm): the drift watchdog names what blocks the arm from it."""
        return {}

    def restore_objects(self, poses: dict[str, tuple[FloatArray, FloatArray]],
                        clearance_m: float | None = 0.005) -> list[str]:
        """Put movable objects back at these poses (a simulator only). Returns the names left where
        they are because the arm stands in their way now (closer than clearance_m; None: put them
        there whatever the arm); a backend without objects does nothing."""
        return []

    def set_out_fixed_objects(self, poses: dict[str, tuple[FloatArray, FloatArray]]) -> None:
        """Set the scene's fixed objects (a platform, the destination) at these poses, as a recording's
        layout had them (a simulator only; movable ones are left to restore_objects). Others: nothing."""
        return None

    def go_home(self, moving_time_s: float = 2.0, blocking: bool = True) -> CommandReport:
        return self.move_to(self.profile.home_rad, moving_time_s, blocking)

    def go_to_sleep(self, moving_time_s: float = 2.0, blocking: bool = True) -> CommandReport:
        return self.move_to(self.profile.sleep_rad, moving_time_s, blocking)

    def __enter__(self) -> Device:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()
