"""Labelled gesture hands for tests and the bench: the demo hand's skeleton posed as each gesture.

Every gesture class of :data:`handteach.hand.gestures.CLASSES` has a pose here, built from the
demo hand's skeleton (its finger lengths and curl law, :func:`finger_chain_m`) with the thumb
placed for the pose. :func:`labelled_hands` varies each pose: the hand's size (0.75–1.3 of the
adult hand), its in-plane rotation (up to ±30°), a small tilt out of the image plane (±10°),
the fingers' curl and spread, a little landmark noise, and the left hand (a mirrored right
hand). Each hand is seen two ways:

- ``demo``: as the demo hand is seen (a scaled orthographic camera: image = centre + scale ×
  world xy; world landmarks are the skeleton in metres);
- ``vr``: as a headset reports it, 25 WebXR joints in ``local-floor`` space placed in front of
  the operator, turned into an observation through the virtual camera (``hand_observation``),
  the path a VR hand takes into the app.

The label is the class the classifier should give as its best gesture; the pointing, victory
and open-palm hands are also ``fingers_1``, ``fingers_2`` and ``fingers_5``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from handteach.hand.features import palm_center_px
from handteach.hand.gestures import CLASSES, COUNT_ALIASES
from handteach.hand.landmarks import NUM_LANDMARKS, HandObservation, Landmark
from handteach.hand.webxr import hand_observation
from handteach.tracking.demo_hand import finger_chain_m
from handteach.tracking.vr_hand_poses import webxr_from_landmarks

FloatArray = NDArray[np.float64]

FINGERS = ("index", "middle", "ring", "pinky")
_FINGER_IDS: Mapping[str, tuple[Landmark, Landmark, Landmark, Landmark]] = {
    "index": (Landmark.INDEX_MCP, Landmark.INDEX_PIP, Landmark.INDEX_DIP, Landmark.INDEX_TIP),
    "middle": (Landmark.MIDDLE_MCP, Landmark.MIDDLE_PIP, Landmark.MIDDLE_DIP, Landmark.MIDDLE_TIP),
    "ring": (Landmark.RING_MCP, Landmark.RING_PIP, Landmark.RING_DIP, Landmark.RING_TIP),
    "pinky": (Landmark.PINKY_MCP, Landmark.PINKY_PIP, Landmark.PINKY_DIP, Landmark.PINKY_TIP),
}


@dataclass(frozen=True)
class GesturePose:
    """Which long fingers are out, how the thumb is held, how far the fingers spread."""

    out: frozenset[str]     # long fingers extended; the others curled
    thumb: str              # open | out | folded | wrapped
    spread: float = 1.0     # times the skeleton's own finger spread
    thumb_points: str = ""  # thumbs up/down: "up" or "down" (the whole hand is turned for it)


POSES: Mapping[str, GesturePose] = {
    "open_palm": GesturePose(frozenset(FINGERS), "open", 1.3),
    "fist": GesturePose(frozenset(), "wrapped"),
    "thumbs_up": GesturePose(frozenset(), "out", thumb_points="up"),
    "thumbs_down": GesturePose(frozenset(), "out", thumb_points="down"),
    "pointing": GesturePose(frozenset({"index"}), "folded"),
    "victory": GesturePose(frozenset({"index", "middle"}), "folded", 2.5),
    "fingers_3": GesturePose(frozenset({"index", "middle", "ring"}), "folded", 1.3),
    "fingers_4": GesturePose(frozenset(FINGERS), "folded", 1.3),
}
assert set(POSES) == set(CLASSES)

# the thumb of the demo hand's skeleton (a right hand, palm to the camera, wrist at the origin;
# x right, y down, z away from the camera) [m]
_THUMB_CMC = np.array([-0.022, -0.022, -0.005])
_THUMB_OPEN = np.array([[-0.045, -0.040, -0.012], [-0.062, -0.060, -0.016], [-0.075, -0.078, -0.018]])
_THUMB_OUT_DIRECTION = np.array([-1.0, -0.45, -0.3]) / np.linalg.norm([-1.0, -0.45, -0.3])
_THUMB_BONES_M = (0.032, 0.028)   # MCP → IP, IP → tip


def _unit(v: FloatArray) -> FloatArray:
    return v / float(np.linalg.norm(v))


def _rotation(axis: FloatArray, angle_rad: float) -> FloatArray:
    k = _unit(np.asarray(axis, dtype=float))
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1.0 - math.cos(angle_rad)) * (K @ K)


def _rotation_between(a: FloatArray, b: FloatArray) -> FloatArray:
    """The smallest rotation taking direction a onto direction b."""
    a, b = _unit(a), _unit(b)
    axis = np.cross(a, b)
    s = float(np.linalg.norm(axis))
    if s < 1e-9:
        return np.eye(3) if float(np.dot(a, b)) > 0 else _rotation(np.array([0.0, 0.0, 1.0]), math.pi)
    return _rotation(axis, math.atan2(s, float(np.dot(a, b))))


def gesture_skeleton_m(label: str, open_curl: float = 0.08, closed_curl: float = 1.0,
                       spread: float | None = None) -> FloatArray:
    """(21, 3) landmarks [m] of the skeleton in a gesture's pose: a right hand, palm to the
    camera, fingers up, centred on its palm (as :func:`hand_skeleton_m`). Thumbs up and down
    are turned so that the thumb points up (down) in the picture."""
    pose = POSES[label]
    p = np.zeros((NUM_LANDMARKS, 3))
    spread_scale = pose.spread if spread is None else spread
    for finger in FINGERS:
        curl = open_curl if finger in pose.out else closed_curl
        p[list(_FINGER_IDS[finger])] = finger_chain_m(finger, curl, spread_scale)
    p[Landmark.THUMB_CMC] = _THUMB_CMC
    if pose.thumb == "open":
        p[[Landmark.THUMB_MCP, Landmark.THUMB_IP, Landmark.THUMB_TIP]] = _THUMB_OPEN
    elif pose.thumb == "out":
        mcp = np.array([-0.045, -0.036, -0.012])
        ip = mcp + _THUMB_BONES_M[0] * _THUMB_OUT_DIRECTION
        p[[Landmark.THUMB_MCP, Landmark.THUMB_IP, Landmark.THUMB_TIP]] = (
            mcp, ip, ip + _THUMB_BONES_M[1] * _THUMB_OUT_DIRECTION)
    else:
        # folded or wrapped: the tip lies on the curled fingers (in front of the palm), or across
        # the palm by the ring finger's knuckle when no finger but the pinky is curled
        curled = [f for f in ("middle", "ring") if f not in pose.out]
        if pose.thumb == "wrapped":
            curled = ["index", "middle"]
        if curled:
            on = [p[_FINGER_IDS[f][k]] for f in curled for k in (1, 2)]   # their PIP and DIP
            tip = np.mean(on, axis=0) + np.array([0.0, 0.0, -0.009])
        else:
            tip = p[Landmark.RING_MCP] + np.array([-0.006, 0.014, -0.012])
        mcp = np.array([-0.036, -0.034, -0.018])
        ip = 0.5 * (mcp + tip) + np.array([-0.004, 0.004, -0.012])
        p[[Landmark.THUMB_MCP, Landmark.THUMB_IP, Landmark.THUMB_TIP]] = (mcp, ip, tip)
    if pose.thumb_points:
        target = np.array([0.0, -1.0, 0.0]) if pose.thumb_points == "up" else np.array([0.0, 1.0, 0.0])
        R = _rotation_between(p[Landmark.THUMB_TIP] - p[Landmark.THUMB_MCP], target)
        p = p @ R.T
    p[:, :2] -= palm_center_px(p)
    return p


@dataclass(frozen=True)
class LabelledHand:
    label: str                     # the class the classifier should give (GestureResult.best)
    observation: HandObservation
    source: str                    # demo | vr
    size: float                    # hand size, times the adult skeleton's
    roll_deg: float                # in-plane rotation (in the picture)
    mirrored: bool                 # a left hand

    @property
    def names(self) -> frozenset[str]:
        """Every name this hand shows: the label and its count alias."""
        alias = COUNT_ALIASES.get(self.label)
        return frozenset({self.label} | ({alias} if alias else set()))


def _varied_skeleton(label: str, rng: np.random.Generator, size: float, roll_deg: float,
                     mirrored: bool) -> FloatArray:
    """The pose with jittered curls and spread, turned, tilted, sized, mirrored, noisy [m];
    x right, y down, z away from the camera, centred on the palm."""
    pose = POSES[label]
    open_curl = float(rng.uniform(0.0, 0.2))
    closed_curl = float(rng.uniform(0.8, 1.05))
    spread = pose.spread * float(rng.uniform(0.7, 1.3))
    p = gesture_skeleton_m(label, open_curl, closed_curl, spread)
    tilt_x, tilt_y = (math.radians(float(v)) for v in rng.uniform(-10.0, 10.0, size=2))
    R = (_rotation(np.array([0.0, 0.0, 1.0]), math.radians(roll_deg))
         @ _rotation(np.array([1.0, 0.0, 0.0]), tilt_x) @ _rotation(np.array([0.0, 1.0, 0.0]), tilt_y))
    p = (p @ R.T) * size
    p = p + rng.normal(0.0, 0.0015 * size, size=p.shape)
    if mirrored:
        p[:, 0] = -p[:, 0]
    return p


def _demo_observation(world_m: FloatArray, handedness: str, rng: np.random.Generator,
                      image_size: tuple[int, int] = (640, 480)) -> HandObservation:
    """Seen as the demo hand is: a scaled orthographic camera, the hand 60–170 px big."""
    w, h = image_size
    prof_m = float(np.linalg.norm(world_m[Landmark.MIDDLE_MCP] - world_m[Landmark.WRIST]))
    scale = float(rng.uniform(60.0, 170.0)) / prof_m
    image_px = world_m * scale
    image_px[:, :2] += (float(rng.uniform(0.3, 0.7)) * w, float(rng.uniform(0.35, 0.65)) * h)
    return HandObservation(image_px, world_m, handedness, 1.0, 0.0, image_size)


def _vr_observation(world_m: FloatArray, handedness: str, rng: np.random.Generator) -> HandObservation:
    """Reported by a headset: WebXR joints in local-floor space (+y up, +z towards the operator),
    the hand 0.25–0.55 m in front of the operator's eyes, through the virtual camera."""
    local = np.column_stack([world_m[:, 0], -world_m[:, 1], world_m[:, 2]])
    centre = np.array([float(rng.uniform(-0.15, 0.15)), float(rng.uniform(1.05, 1.35)),
                       -float(rng.uniform(0.25, 0.55))])
    joints = webxr_from_landmarks(local) + centre
    return hand_observation(joints, handedness.lower(), 0.0)


def labelled_hands(source: str = "demo", per_label: int = 40, seed: int = 0,
                   labels: tuple[str, ...] = CLASSES) -> list[LabelledHand]:
    """``per_label`` hands of each label seen as ``source`` (demo | vr): sizes 0.75–1.3, rolls
    spread evenly over ±30°, every other hand a left one."""
    if source not in ("demo", "vr"):
        raise ValueError(f"source must be 'demo' or 'vr', not {source!r}")
    rng = np.random.default_rng(seed)
    hands: list[LabelledHand] = []
    rolls = np.linspace(-30.0, 30.0, per_label) if per_label > 1 else np.zeros(1)
    sizes = np.linspace(0.75, 1.3, 5)
    for label in labels:
        for k in range(per_label):
            size = float(sizes[k % len(sizes)])
            roll = float(rolls[(k * 7) % per_label])   # a roll order that does not follow the size's
            mirrored = k % 2 == 1
            handedness = "Left" if mirrored else "Right"
            world_m = _varied_skeleton(label, rng, size, roll, mirrored)
            if source == "demo":
                obs = _demo_observation(world_m, handedness, rng)
            else:
                obs = _vr_observation(world_m, handedness, rng)
            hands.append(LabelledHand(label, obs, source, size, roll, mirrored))
    return hands

