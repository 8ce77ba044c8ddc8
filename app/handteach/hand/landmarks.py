"""The tracked hand: 21 MediaPipe landmarks with named indices, and one observation of them."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class Landmark(IntEnum):
    """MediaPipe Hands landmark order."""

    WRIST = 0
    THUMB_CMC = 1
    THUMB_MCP = 2
    THUMB_IP = 3
    THUMB_TIP = 4
    INDEX_MCP = 5
    INDEX_PIP = 6
    INDEX_DIP = 7
    INDEX_TIP = 8
    MIDDLE_MCP = 9
    MIDDLE_PIP = 10
    MIDDLE_DIP = 11
    MIDDLE_TIP = 12
    RING_MCP = 13
    RING_PIP = 14
    RING_DIP = 15
    RING_TIP = 16
    PINKY_MCP = 17
    PINKY_PIP = 18
    PINKY_DIP = 19
    PINKY_TIP = 20


NUM_LANDMARKS = 21

# Bones of the hand skeleton, for drawing.
HAND_CONNECTIONS: tuple[tuple[Landmark, Landmark], ...] = (
    (Landmark.WRIST, Landmark.THUMB_CMC), (Landmark.THUMB_CMC, Landmark.THUMB_MCP),
    (Landmark.THUMB_MCP, Landmark.THUMB_IP), (Landmark.THUMB_IP, Landmark.THUMB_TIP),
    (Landmark.WRIST, Landmark.INDEX_MCP), (Landmark.INDEX_MCP, Landmark.INDEX_PIP),
    (Landmark.INDEX_PIP, Landmark.INDEX_DIP), (Landmark.INDEX_DIP, Landmark.INDEX_TIP),
    (Landmark.INDEX_MCP, Landmark.MIDDLE_MCP), (Landmark.MIDDLE_MCP, Landmark.MIDDLE_PIP),
    (Landmark.MIDDLE_PIP, Landmark.MIDDLE_DIP), (Landmark.MIDDLE_DIP, Landmark.MIDDLE_TIP),
    (Landmark.MIDDLE_MCP, Landmark.RING_MCP), (Landmark.RING_MCP, Landmark.RING_PIP),
    (Landmark.RING_PIP, Landmark.RING_DIP), (Landmark.RING_DIP, Landmark.RING_TIP),
    (Landmark.RING_MCP, Landmark.PINKY_MCP), (Landmark.WRIST, Landmark.PINKY_MCP),
    (Landmark.PINKY_MCP, Landmark.PINKY_PIP), (Landmark.PINKY_PIP, Landmark.PINKY_DIP),
    (Landmark.PINKY_DIP, Landmark.PINKY_TIP),
)


@dataclass(frozen=True)
class HandObservation:
    """One hand seen in one frame.

    ``capture_time_s`` is the monotonic time at which the frame was captured; every later
    stage carries it along so latency can be measured end to end.
    """

    image_px: FloatArray            # (21, 3): x, y in pixels, z in MediaPipe's relative depth units
    world_m: FloatArray             # (21, 3): metric, origin near the hand's centre (MediaPipe world)
    handedness: str                 # "Right" / "Left" as MediaPipe reports it
    score: float                    # handedness/presence confidence, 0..1
    capture_time_s: float
    image_size: tuple[int, int]     # (width, height) [px] of the frame
    frame_index: int = -1
    extras: dict[str, float] = field(default_factory=dict)
    # (21, 3) landmarks in the camera frame [m] where the source measures them (a VR headset
    # through its virtual camera): the wrist's pose is then read, not fitted
    camera_m: FloatArray | None = None

    def point_px(self, landmark: Landmark) -> FloatArray:
        return self.image_px[int(landmark), :2]

    def point_m(self, landmark: Landmark) -> FloatArray:
        return self.world_m[int(landmark)]

    def is_valid(self) -> bool:
        """Finite landmarks that lie inside (or at the edge of) the image."""
        if self.image_px.shape != (NUM_LANDMARKS, 3) or self.world_m.shape != (NUM_LANDMARKS, 3):
            return False
        if not (np.all(np.isfinite(self.image_px)) and np.all(np.isfinite(self.world_m))):
            return False
        if self.camera_m is not None and (self.camera_m.shape != (NUM_LANDMARKS, 3)
                                          or not np.all(np.isfinite(self.camera_m))):
            return False
        w, h = self.image_size
        xy = self.image_px[:, :2]
        margin = 0.1 * max(w, h)  # MediaPipe extrapolates a little past the border
        return bool(np.all(xy >= -margin) and np.all(xy[:, 0] <= w + margin) and np.all(xy[:, 1] <= h + margin))
