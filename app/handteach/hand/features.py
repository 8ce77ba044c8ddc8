"""Hand features the Seed-B mapping reads: centre, depth proxy, pinch, activation pose.

All image quantities are in pixels of the observation's frame. ``image_px[:, 2]`` holds
MediaPipe's relative depth scaled to pixels (MediaPipe gives it on roughly the same scale as
x), so the 3D distance ``prof = |P9 - P0|`` is in pixels as in the Seed-B paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from handteach.hand.landmarks import HandObservation, Landmark

FloatArray = NDArray[np.float64]

# The palm's rigid points: their mean is a hand centre that does not move when fingers curl.
PALM_LANDMARKS: tuple[Landmark, ...] = (
    Landmark.WRIST, Landmark.INDEX_MCP, Landmark.MIDDLE_MCP, Landmark.RING_MCP, Landmark.PINKY_MCP,
)
# Seed B's activation pose: any of these fingers raised (tip above its MCP in the image).
ACTIVATION_FINGERS: tuple[tuple[Landmark, Landmark], ...] = (
    (Landmark.MIDDLE_TIP, Landmark.MIDDLE_MCP),
    (Landmark.RING_TIP, Landmark.RING_MCP),
    (Landmark.PINKY_TIP, Landmark.PINKY_MCP),
)


@dataclass(frozen=True)
class HandFeatures:
    center_px: FloatArray          # (2,) palm centre in the image [px]
    prof_px: float                 # |P9 - P0| in 3D [px]: grows as the hand comes closer
    pinch_px: float                # |P4 - P8| in the image plane [px] (the paper's measure)
    pinch_ratio: float             # 3D |P4 - P8| / 3D |P9 - P0|: independent of distance and resolution
    active: bool                   # activation pose present
    image_size: tuple[int, int]    # (width, height) [px]
    capture_time_s: float


def palm_center_px(image_px: FloatArray) -> FloatArray:
    return np.mean(image_px[[int(lm) for lm in PALM_LANDMARKS], :2], axis=0)


def prof_px(image_px: FloatArray) -> float:
    return float(np.linalg.norm(image_px[Landmark.MIDDLE_MCP] - image_px[Landmark.WRIST]))


def pinch_px(image_px: FloatArray) -> float:
    return float(np.linalg.norm(image_px[Landmark.THUMB_TIP, :2] - image_px[Landmark.INDEX_TIP, :2]))


def activation_pose(image_px: FloatArray) -> bool:
    """A middle, ring or pinky tip above (smaller image y than) its MCP."""
    return any(bool(image_px[tip, 1] < image_px[mcp, 1]) for tip, mcp in ACTIVATION_FINGERS)


def compute_features(observation: HandObservation) -> HandFeatures:
    p = observation.image_px
    prof = prof_px(p)
    pinch_3d = float(np.linalg.norm(p[Landmark.THUMB_TIP] - p[Landmark.INDEX_TIP]))
    return HandFeatures(
        center_px=palm_center_px(p),
        prof_px=prof,
        pinch_px=pinch_px(p),
        pinch_ratio=pinch_3d / prof if prof > 1e-9 else float("inf"),
        active=activation_pose(p),
        image_size=observation.image_size,
        capture_time_s=observation.capture_time_s,
    )


class HandPresence:
    """Hand lost / found from a stream of observations (None or invalid = no hand)."""

    def __init__(self) -> None:
        self.present = False
        self.lost_since_s: float | None = None

    def update(self, observation: HandObservation | None, now_s: float) -> str | None:
        """Feed one frame's result; returns "found", "lost" or None (no change)."""
        seen = observation is not None and observation.is_valid()
        if seen and not self.present:
            self.present, self.lost_since_s = True, None
            return "found"
        if not seen and self.present:
            self.present, self.lost_since_s = False, now_s
            return "lost"
        return None
