"""WebXR hand joints → the 21 MediaPipe landmarks, and the virtual camera that sees them.

A headset reports 25 joints per hand in metres (``local-floor`` space: +y up, the operator
looks along −z at the start of the session). The rest of the pipeline reads MediaPipe's 21
landmarks, in pixels (the Seed-B mapping) and in metres (the Cartesian mapping). Dropping the
four finger metacarpals gives the 21 joints; a virtual camera in front of the operator, looking
back at them, gives the pixels. Its image is a selfie view like a webcam preview: the
operator's right is the image's right, so a hand moved right drives the arm as a hand moved
to the right of a camera image does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from handteach.hand.features import PALM_LANDMARKS
from handteach.hand.landmarks import NUM_LANDMARKS, HandObservation

FloatArray = NDArray[np.float64]

WEBXR_JOINTS: tuple[str, ...] = (
    "wrist",
    "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal", "thumb-tip",
    *(f"{finger}-finger-{part}" for finger in ("index", "middle", "ring", "pinky")
      for part in ("metacarpal", "phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip")),
)
NUM_WEBXR_JOINTS = 25

# MediaPipe landmark k is WebXR joint MEDIAPIPE_FROM_WEBXR[k]: the thumb's four joints map one
# to one; a finger's MCP is its phalanx-proximal joint (the metacarpal bones have no landmark).
MEDIAPIPE_FROM_WEBXR: tuple[int, ...] = (0, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 14, 16, 17, 18, 19, 21, 22, 23, 24)

# WebXR names the real hand; MediaPipe labels as if the image were mirrored, which the
# virtual camera's image is: the labels agree.
HANDEDNESS_LABELS = {"right": "Right", "left": "Left"}


def webxr_to_mediapipe(joints_m: FloatArray) -> FloatArray:
    """(25, 3) WebXR joints → (21, 3) in MediaPipe's landmark order (same frame, same units)."""
    joints = np.asarray(joints_m, dtype=float)
    if joints.shape != (NUM_WEBXR_JOINTS, 3):
        raise ValueError(f"a WebXR hand has {NUM_WEBXR_JOINTS} joints of 3 coordinates, not shape {joints.shape}")
    return joints[list(MEDIAPIPE_FROM_WEBXR)]


@dataclass(frozen=True)
class VirtualCamera:
    """A pinhole camera in ``local-floor`` space, in front of the operator, facing them.

    The defaults put a 640x480 image's Seed-B ranges (hand size 60–170 px, the image's width
    and height) over a comfortable reach: a hand 0.15–0.6 m in front of a standing operator's
    eyes (0.7–0.25 m from the lens; 0.45 m in front leans the arm's shoulder a little back),
    ±0.28 m sideways and 1.0–1.4 m above the floor at 0.45 m.
    """

    position_m: tuple[float, float, float] = (0.0, 1.2, -0.85)  # in front of the operator (−z)
    focal_px: float = 450.0                                        # a 71° wide view
    image_size: tuple[int, int] = (640, 480)                      # (width, height) [px]

    def __post_init__(self) -> None:
        w, h = self.image_size
        if w <= 0 or h <= 0 or not np.isfinite(self.focal_px) or self.focal_px <= 0:
            raise ValueError(f"bad virtual camera: image {self.image_size}, focal length {self.focal_px} px")
        if not np.all(np.isfinite(self.position_m)):
            raise ValueError(f"bad virtual camera position {self.position_m}")

    def to_camera_m(self, points_m: FloatArray) -> FloatArray:
        """local-floor points → the camera frame: x to the operator's right (the image's right),
        y down, z away from the lens (towards the operator). A mirror image's frame."""
        p = np.asarray(points_m, dtype=float) - np.asarray(self.position_m, dtype=float)
        return np.column_stack([p[:, 0], -p[:, 1], p[:, 2]])

    def project_px(self, points_cam_m: FloatArray) -> FloatArray:
        """(N, 3) camera-frame points → (N, 3) x, y [px] and z: depth relative to the first
        point (the wrist) in pixels, as MediaPipe scales its relative depth."""
        p = np.asarray(points_cam_m, dtype=float)
        w, h = self.image_size
        depth = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = 0.5 * w + self.focal_px * p[:, 0] / depth
            v = 0.5 * h + self.focal_px * p[:, 1] / depth
            z = self.focal_px * (depth - depth[0]) / depth[0]
        return np.column_stack([u, v, z])


def hand_observation(joints_m: FloatArray, handedness: str, capture_time_s: float,
                     camera: VirtualCamera | None = None, frame_index: int = -1) -> HandObservation:
    """One WebXR hand as the observation a camera frame would give.

    ``world_m`` is MediaPipe-like (camera axes, origin at the palm's centre); ``camera_m``
    carries the landmarks in the virtual camera's frame, so the Cartesian mapping reads the
    wrist directly instead of fitting a pose. A hand behind the lens is returned as it is:
    its landmarks fail ``is_valid`` and the live loop treats it as no hand.
    """
    camera = camera or VirtualCamera()
    label = HANDEDNESS_LABELS.get(handedness)
    if label is None:
        raise ValueError(f"handedness must be 'right' or 'left', not {handedness!r}")
    points_cam = camera.to_camera_m(webxr_to_mediapipe(joints_m))
    image_px = camera.project_px(points_cam)
    if not np.all(points_cam[:, 2] > 1e-3):
        image_px = np.full((NUM_LANDMARKS, 3), np.nan)   # behind the camera: no image
    centre = points_cam[[int(lm) for lm in PALM_LANDMARKS]].mean(axis=0)
    return HandObservation(image_px=image_px, world_m=points_cam - centre, handedness=label, score=1.0,
                           capture_time_s=float(capture_time_s), image_size=camera.image_size,
                           frame_index=frame_index, camera_m=points_cam)
