"""Pictures of recorded states: the sim's arm and scene posed from a recording, no physics.

The arm is put at the recorded joint positions and the objects at their recorded poses
(``resetJointState`` / ``resetBasePositionAndOrientation``); nothing is stepped, so the
picture shows what was recorded, not what the simulator would make of it. PyBullet's
TinyRenderer draws on the CPU: no GPU or display needed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from handteach.devices.sim import SimConfig, SimDevice, pybullet
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene

ImageRGB = NDArray[np.uint8]
FloatArray = NDArray[np.float64]


class SceneRenderer:
    """Renders (H, W, 3) uint8 frames of one arm in one scene from a fixed scene camera."""

    def __init__(self, profile: RobotProfile, scene: str | Scene | None = None,
                 width_px: int = 320, height_px: int = 240) -> None:
        if width_px < 16 or height_px < 16 or width_px % 2 or height_px % 2:
            raise ValueError(f"scene camera size {width_px}x{height_px}: both even and at least 16 px (yuv420p)")
        self.width_px = width_px
        self.height_px = height_px
        self.profile = profile
        self._sim = SimDevice(profile, scene, realtime=False, config=SimConfig(start_pose="home"))
        self._sim.connect()
        self._view, self._projection = self._camera()
        # objects a recording says nothing about stay where the scene starts them (fixed ones too:
        # a generated episode's layout moved them for its own frames only)
        self._start_poses = self._sim.placed_object_poses()

    @property
    def scene(self) -> Scene:
        return self._sim.scene

    def _camera(self) -> tuple[list[float], list[float]]:
        # look at the arm's working area from the front-left, framed by its reach at home
        poses = self._sim.link_poses()
        reach_m = max(float(np.linalg.norm(T[:3, 3])) for T in poses.values())
        reach_m = max(reach_m, 0.1)
        target = [0.45 * reach_m, 0.0, 0.25 * reach_m]
        view = self._sim.client.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=target, distance=1.9 * reach_m, yaw=50.0, pitch=-28.0, roll=0.0, upAxisIndex=2)
        projection = self._sim.client.computeProjectionMatrixFOV(
            fov=50.0, aspect=self.width_px / self.height_px, nearVal=0.01, farVal=20.0 * reach_m)
        return list(view), list(projection)

    def render(self, q_rad: FloatArray, gripper_width_m: float,
               objects: dict[str, tuple[FloatArray, FloatArray]] | None = None) -> ImageRGB:
        self._sim.show_state(q_rad, gripper_width_m, {**self._start_poses, **(objects or {})})
        _, _, rgba, _, _ = self._sim.client.getCameraImage(
            self.width_px, self.height_px, viewMatrix=self._view, projectionMatrix=self._projection,
            renderer=pybullet.ER_TINY_RENDERER, shadow=0, lightDirection=[1.0, 1.0, 2.0])
        image = np.asarray(rgba, dtype=np.uint8).reshape(self.height_px, self.width_px, 4)
        return np.ascontiguousarray(image[:, :, :3])

    def close(self) -> None:
        self._sim.disconnect()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
