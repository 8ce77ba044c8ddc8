"""The hand's pose in metres: wrist position and orientation in the camera frame.

MediaPipe gives each hand twice: image landmarks [px] and metric "world" landmarks around
the hand's own centre (no position in the room). Fitting the world landmarks to the image
landmarks with the camera intrinsics (a PnP problem) gives the rigid transform that places
the metric hand in front of the camera, and with it the wrist's position and orientation.

A source that measures the landmarks in 3D (a VR headset, through its virtual camera) puts them
in ``HandObservation.camera_m``; the pose is then read from them, not fitted.

Camera frame: x right, y down, z out of the lens (OpenCV). Intrinsics default to a pinhole
with a typical webcam field of view; a calibration replaces them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from handteach.hand.landmarks import HandObservation, Landmark

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CameraIntrinsics:
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    image_size: tuple[int, int]       # (width, height) [px] these values are for

    @staticmethod
    def from_fov(image_size: tuple[int, int], horizontal_fov_deg: float = 60.0) -> CameraIntrinsics:
        """Square pixels, principal point at the centre; 60 deg is a common webcam's view."""
        w, h = image_size
        if w <= 0 or h <= 0 or not 1.0 < horizontal_fov_deg < 179.0:
            raise ValueError(f"bad image size {image_size} or field of view {horizontal_fov_deg}")
        f = 0.5 * w / np.tan(0.5 * np.radians(horizontal_fov_deg))
        return CameraIntrinsics(f, f, 0.5 * w, 0.5 * h, (int(w), int(h)))

    @staticmethod
    def from_matrix(K: FloatArray, image_size: tuple[int, int]) -> CameraIntrinsics:
        """From a calibrated 3x3 camera matrix."""
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError("camera matrix must be a finite 3x3 with positive focal lengths")
        return CameraIntrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                                (int(image_size[0]), int(image_size[1])))

    def scaled_to(self, image_size: tuple[int, int]) -> CameraIntrinsics:
        """The same camera at another resolution (same field of view)."""
        sx = image_size[0] / self.image_size[0]
        sy = image_size[1] / self.image_size[1]
        if sx == 1.0 and sy == 1.0:
            return self
        return CameraIntrinsics(self.fx_px * sx, self.fy_px * sy, self.cx_px * sx, self.cy_px * sy,
                                (int(image_size[0]), int(image_size[1])))

    @property
    def matrix(self) -> FloatArray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    def project(self, points_cam_m: FloatArray) -> FloatArray:
        """(N, 3) camera-frame points [m] → (N, 2) pixels."""
        p = np.asarray(points_cam_m, dtype=float)
        return np.column_stack([self.fx_px * p[:, 0] / p[:, 2] + self.cx_px,
                                self.fy_px * p[:, 1] / p[:, 2] + self.cy_px])


def hand_frame(points_m: FloatArray) -> FloatArray:
    """R_hand_to_frame of 21 landmarks given in some frame.

    x: wrist → middle-finger MCP (along the fingers), z: palm normal (index MCP × pinky MCP
    seen from the wrist, out of the palm for a right hand), y = z × x.
    """
    p = np.asarray(points_m, dtype=float)
    wrist = p[Landmark.WRIST]
    x = p[Landmark.MIDDLE_MCP] - wrist
    across = p[Landmark.INDEX_MCP] - p[Landmark.PINKY_MCP]
    z = np.cross(x, across)
    x = x / np.linalg.norm(x)
    z = z / np.linalg.norm(z)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


@dataclass(frozen=True)
class HandPose:
    wrist_cam_m: FloatArray           # (3,) wrist position in the camera frame [m]
    R_hand_to_cam: FloatArray         # (3, 3) hand frame (see hand_frame) in the camera frame
    landmarks_cam_m: FloatArray       # (21, 3) every landmark in the camera frame [m]
    reprojection_px: float            # RMS image error of the fit: large = unreliable
    capture_time_s: float

    def point_cam_m(self, landmark: Landmark) -> FloatArray:
        return self.landmarks_cam_m[int(landmark)]


class HandPoseEstimator:
    """PnP of MediaPipe world landmarks onto image landmarks, frame after frame.

    Each fit starts from the previous one (``useExtrinsicGuess``), which keeps the depth
    from flipping between the two mirror solutions a nearly planar hand allows.
    """

    def __init__(self, intrinsics: CameraIntrinsics | None = None, max_reprojection_px: float = 25.0) -> None:
        self.intrinsics = intrinsics
        self.max_reprojection_px = float(max_reprojection_px)
        self._rvec: FloatArray | None = None
        self._tvec: FloatArray | None = None

    def reset(self) -> None:
        self._rvec = self._tvec = None

    def estimate(self, observation: HandObservation) -> HandPose | None:
        """The hand's pose, or None where the landmarks do not allow a trustworthy fit."""
        if not observation.is_valid():
            return None
        if observation.camera_m is not None:
            return self._measured(observation, observation.camera_m)
        K_intr = (self.intrinsics.scaled_to(observation.image_size) if self.intrinsics is not None
                  else CameraIntrinsics.from_fov(observation.image_size))
        K = K_intr.matrix
        object_points = np.ascontiguousarray(observation.world_m, dtype=np.float64)
        image_points = np.ascontiguousarray(observation.image_px[:, :2], dtype=np.float64)
        if np.ptp(object_points, axis=0).max() < 1e-3:
            return None  # a degenerate (collapsed) hand
        guess = self._rvec is not None and self._tvec is not None
        if guess:
            rvec0, tvec0 = self._rvec.copy(), self._tvec.copy()  # type: ignore[union-attr]
        else:
            rvec0, tvec0 = self._initial_guess(object_points, image_points, K_intr)
        ok, rvec, tvec = cv2.solvePnP(object_points, image_points, K, None, rvec0, tvec0,
                                      useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok or not np.all(np.isfinite(rvec)) or not np.all(np.isfinite(tvec)) or tvec[2, 0] <= 0:
            self.reset()
            return None
        R, _ = cv2.Rodrigues(rvec)
        points_cam = object_points @ R.T + tvec.reshape(1, 3)
        if np.any(points_cam[:, 2] <= 0):
            self.reset()
            return None
        error = K_intr.project(points_cam) - image_points
        rms = float(np.sqrt(np.mean(np.sum(error * error, axis=1))))
        if rms > self.max_reprojection_px:
            self.reset()
            return None
        self._rvec, self._tvec = np.asarray(rvec, dtype=float), np.asarray(tvec, dtype=float)
        return HandPose(
            wrist_cam_m=points_cam[Landmark.WRIST].copy(),
            R_hand_to_cam=R @ hand_frame(object_points),
            landmarks_cam_m=points_cam,
            reprojection_px=rms,
            capture_time_s=observation.capture_time_s,
        )

    @staticmethod
    def _measured(observation: HandObservation, points_cam: FloatArray) -> HandPose | None:
        """The source measured the landmarks in the camera frame: nothing to fit."""
        points = np.asarray(points_cam, dtype=float)
        if np.ptp(points, axis=0).max() < 1e-3:
            return None
        return HandPose(wrist_cam_m=points[Landmark.WRIST].copy(), R_hand_to_cam=hand_frame(points),
                        landmarks_cam_m=points.copy(), reprojection_px=0.0,
                        capture_time_s=observation.capture_time_s)

    @staticmethod
    def _initial_guess(object_points: FloatArray, image_points: FloatArray,
                       K: CameraIntrinsics) -> tuple[FloatArray, FloatArray]:
        """Hand facing the camera at the depth its apparent size implies."""
        size_m = float(np.linalg.norm(np.ptp(object_points, axis=0)))
        size_px = float(np.linalg.norm(np.ptp(image_points, axis=0)))
        depth = K.fx_px * size_m / max(size_px, 1.0)
        centre_px = image_points.mean(axis=0)
        x = (centre_px[0] - K.cx_px) / K.fx_px * depth
        y = (centre_px[1] - K.cy_px) / K.fy_px * depth
        tvec = np.array([[x], [y], [depth]]) - object_points.mean(axis=0).reshape(3, 1)
        return np.zeros((3, 1)), tvec
