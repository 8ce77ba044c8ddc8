"""The objects as the simulated workspace camera finds them by their markers, for a simulated arm
stepped by its caller (a validation, a generation): each ``poses()`` renders the arm's world as
it stands now, through the scene camera, and locates the marked objects in that image with the
camera's calibration (:func:`calibrate_in_sim`: board views → intrinsics → the board on the
table → extrinsics, the same code a real camera's frames go through). Nothing of the
simulator's own object poses reaches the answer except through the picture.

An object without a marker (the destination disc, a platform) is a fixture: where the scene
file puts it, labelled so. A moved fixture cannot be seen, so a caller that moves one refuses
the camera as its pose source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from handteach.robot.object_pose import ObjectPoseReading
from handteach.robot.scene import Scene

CALIBRATION_VIEWS = 24


@dataclass(frozen=True)
class CameraCalibrationCheck:
    """The calibration a camera pose source uses, against the scene camera it calibrated."""

    views_kept: int
    fx_err_pct: float
    extrinsics_err_mm: float
    extrinsics_err_deg: float


class SimMarkerPoses:
    """An ObjectPoseSource on the sim clock: the marked objects located in a fresh image of the
    arm's world at each call, the unmarked ones where the scene file puts them."""

    def __init__(self, arm: Any, scene: Scene, camera_name: str = "workspace", seed: int = 0,
                 views: int = CALIBRATION_VIEWS) -> None:
        from handteach.devices.cameras.sim_calibration import calibrate_in_sim
        from handteach.devices.cameras.sim_render import SimSceneRenderer
        from handteach.vision.intrinsics import rotation_angle_deg
        from handteach.vision.markers import MarkerObjectPoses, scene_object_markers

        self.arm = arm
        self.scene = scene
        self.camera = scene.camera(camera_name)
        self.name = f"camera:{camera_name} markers"
        self.marked = {m.object_name for m in scene_object_markers(scene)}
        if not self.marked:
            raise ValueError(f"scene {scene.name} has no object with a marker: a camera cannot locate its objects")
        self._renderer = SimSceneRenderer(arm.profile, scene)
        try:
            calibration = calibrate_in_sim(self._renderer, self.camera, np.random.default_rng(seed), views=views)
        except Exception:
            self._renderer.close()
            raise
        intr, ext = calibration.intrinsics, calibration.extrinsics
        T_true = self.camera.T_camera_to_base()
        self.calibration = CameraCalibrationCheck(
            calibration.views_kept, 100.0 * (intr.fx / self.camera.K()[0, 0] - 1.0),
            1000.0 * float(np.linalg.norm(ext.T_camera_to_base[:3, 3] - T_true[:3, 3])),
            rotation_angle_deg(ext.T_camera_to_base[:3, :3].T @ T_true[:3, :3]))
        # one image per call: no filtering across calls (the world may have changed in between)
        self._markers = MarkerObjectPoses.for_scene(scene, intr.K, intr.dist, ext.T_camera_to_base,
                                                    camera_name=camera_name, smoothing=1.0, clock=self.now_s)
        self.problems: list[str] = []

    def now_s(self) -> float:
        return float(self.arm.sim_time_s)

    def image(self) -> np.ndarray:
        """The camera's picture of the arm's world now."""
        state = self.arm.state()
        poses = {}
        for obj in self.scene.objects:
            position, quaternion = self.arm.object_pose(obj.name)
            poses[obj.name] = (tuple(float(v) for v in position), tuple(float(v) for v in quaternion))
        return self._renderer.render(self.camera, state.q_rad, state.gripper_width_m, poses)

    def poses(self) -> dict[str, ObjectPoseReading]:
        stamp = self.now_s()
        report = self._markers.feed(self.image(), stamp_s=stamp)
        self.problems = list(report.problems)
        readings = {name: r for name, r in self._markers.poses().items() if r.stamp_s == stamp}
        for obj in self.scene.objects:
            if obj.name in self.marked or obj.name in readings:
                continue
            yaw = float(obj.yaw_rad)
            readings[obj.name] = ObjectPoseReading(np.asarray(obj.position_m, dtype=float),
                                                   np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]),
                                                   stamp, quality=1.0, source="scene file (no marker)")
        return readings

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> SimMarkerPoses:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
