"""Hand poses as a headset would report them: 25 WebXR joints in ``local-floor`` [m].

The emulated headset of the browser tests and of ``handteach bench`` needs hands to show; they
come from the demo hand's skeleton (open, pinching, fingers up or a fist), placed in the room.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from handteach.hand.landmarks import Landmark
from handteach.hand.webxr import MEDIAPIPE_FROM_WEBXR, NUM_WEBXR_JOINTS
from handteach.tracking.demo_hand import hand_skeleton_m

FloatArray = NDArray[np.float64]

# a finger's metacarpal joint sits near the wrist, on the way to its knuckle
METACARPAL_FRACTION = 0.2
_METACARPALS = {5: Landmark.INDEX_MCP, 10: Landmark.MIDDLE_MCP, 15: Landmark.RING_MCP, 20: Landmark.PINKY_MCP}


def webxr_from_landmarks(points_m: FloatArray) -> FloatArray:
    """(21, 3) landmarks → (25, 3) WebXR joints (same frame); metacarpals put between wrist and knuckle."""
    p = np.asarray(points_m, dtype=float)
    joints = np.zeros((NUM_WEBXR_JOINTS, 3))
    joints[list(MEDIAPIPE_FROM_WEBXR)] = p
    for index, knuckle in _METACARPALS.items():
        joints[index] = p[Landmark.WRIST] + METACARPAL_FRACTION * (p[knuckle] - p[Landmark.WRIST])
    return joints


def hand_offsets_m(pinch: float = 0.0, activation: float = 1.0) -> FloatArray:
    """(25, 3) joints of a hand facing forward (palm away from the operator, fingers up),
    relative to its palm centre, local-floor axes: +x right, +y up, +z towards the operator."""
    skeleton = hand_skeleton_m(pinch, activation)        # x right, y down, z away from the viewer
    local = np.column_stack([skeleton[:, 0], -skeleton[:, 1], skeleton[:, 2]])
    return webxr_from_landmarks(local)


def hand_joints_m(palm_center_m: tuple[float, float, float], pinch: float = 0.0,
                  activation: float = 1.0) -> FloatArray:
    """(25, 3) local-floor joints of that hand with its palm centre at ``palm_center_m``."""
    return hand_offsets_m(pinch, activation) + np.asarray(palm_center_m, dtype=float)
