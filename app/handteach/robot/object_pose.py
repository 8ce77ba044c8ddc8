"""Where the scene's objects are now: one reading per object, and the sources that give them.

A source is anything that can tell an object's pose in the arm's base frame: the simulator (its
bodies), a ROS topic per object (``geometry_msgs/PoseStamped`` from a perception node), a camera
that sees markers. The adapted replay asks a source for the objects it needs and refuses to move
when a pose is missing or too old: a replay to where a part used to be is never a guess.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class ObjectPoseError(ValueError):
    """An object's pose is not known now (none, or too old); the message names it."""


def matrix_from_quaternion(quaternion_xyzw: FloatArray) -> FloatArray:
    """3x3 rotation of a unit quaternion (x, y, z, w); normalised first."""
    x, y, z, w = np.asarray(quaternion_xyzw, dtype=float) / np.linalg.norm(quaternion_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def yaw_of(R_object_to_base: FloatArray) -> float:
    """The rotation's heading about the base's z axis [rad] (of its x axis projected on the table)."""
    R = np.asarray(R_object_to_base, dtype=float)
    return float(np.arctan2(R[1, 0], R[0, 0]))


@dataclass(frozen=True)
class ObjectPoseReading:
    """One object's pose in the arm's base frame, and when and how well it was seen."""

    position_m: FloatArray        # (3,) base frame
    quaternion_xyzw: FloatArray   # (4,) base frame
    stamp_s: float                # on the source's clock (time.monotonic() unless it says otherwise)
    quality: float = 1.0          # 0–1: how much to trust it (a simulator: 1)
    source: str = ""              # "sim", "ros:/topic", "camera:NAME"

    @property
    def yaw_rad(self) -> float:
        return yaw_of(matrix_from_quaternion(self.quaternion_xyzw))

    def pose(self) -> FloatArray:
        """T_object_to_base."""
        T = np.eye(4)
        T[:3, :3] = matrix_from_quaternion(self.quaternion_xyzw)
        T[:3, 3] = self.position_m
        return T


class ObjectPoseSource(Protocol):
    """Gives the newest pose of each object it sees; an object it does not see is absent."""

    name: str

    def poses(self) -> dict[str, ObjectPoseReading]: ...

    def now_s(self) -> float:
        """The clock its readings' stamps are on."""


def fresh_poses(source: ObjectPoseSource, names: list[str], max_age_s: float) -> dict[str, ObjectPoseReading]:
    """The named objects' poses, each no older than max_age_s; ObjectPoseError naming the first that
    has none, or only an old one ("no pose for 'cube' for 2.0 s")."""
    readings = source.poses()
    now = source.now_s()
    chosen: dict[str, ObjectPoseReading] = {}
    for name in names:
        reading = readings.get(name)
        if reading is None:
            raise ObjectPoseError(f"no pose for '{name}' from {source.name}: the replay cannot adapt to it")
        age_s = now - reading.stamp_s
        if age_s > max_age_s:
            raise ObjectPoseError(f"no pose for '{name}' for {age_s:.1f} s (from {source.name}; at most "
                                  f"{max_age_s:.1f} s old is used): the replay cannot adapt to where it is now")
        chosen[name] = reading
    return chosen


def wait_for_fresh_poses(source: ObjectPoseSource, names: list[str], max_age_s: float, timeout_s: float,
                         poll_s: float = 0.02) -> dict[str, ObjectPoseReading]:
    """fresh_poses, waiting up to timeout_s for them (a source just subscribed, a camera warming up)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return fresh_poses(source, names, max_age_s)
        except ObjectPoseError:
            if time.monotonic() >= deadline:
                raise
        time.sleep(poll_s)


class FixedObjectPoses:
    """Poses given once (a test, a scene file, a generated episode's scene)."""

    name = "given poses"

    def __init__(self, poses: dict[str, tuple[FloatArray, FloatArray]],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        stamp = self.now_s()
        self._readings = {name: ObjectPoseReading(np.asarray(p, dtype=float), np.asarray(q, dtype=float), stamp,
                                                  source=self.name)
                          for name, (p, q) in poses.items()}

    def poses(self) -> dict[str, ObjectPoseReading]:
        return dict(self._readings)

    def now_s(self) -> float:
        return float(self._clock())
