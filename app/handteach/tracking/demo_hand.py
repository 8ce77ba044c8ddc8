"""The built-in synthetic hand: a scripted hand motion, as landmarks and as a drawn frame.

The script is a list of keyframes in the Seed-B feature space (hand centre, depth proxy
prof, pinch, activation pose). The hand is a fixed skeleton in metres, seen by a scaled
orthographic camera: image pixels = centre + scale * world xy, with the scale chosen so that
|P9 − P0| equals the keyframe's prof. Its features are therefore exactly the scripted ones,
and ``demo_script_from_joint_targets`` can act out any Seed-B joint motion through the
inverse mapping. It lets the app do something useful on a machine with no camera.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from handteach.hand.features import palm_center_px
from handteach.hand.landmarks import HAND_CONNECTIONS, NUM_LANDMARKS, HandObservation, Landmark
from handteach.mapping.seed_b import SeedBConfig, SeedBMapping
from handteach.mapping.workspace import WorkspaceTransform
from handteach.robot.pick_place import JointTarget, seed_b_pick_and_place_targets
from handteach.robot.profile import RobotProfile

if TYPE_CHECKING:
    from handteach.mapping.calibration import CalibrationPrompt

FloatArray = NDArray[np.float64]
BGRImage = NDArray[np.uint8]


@dataclass(frozen=True)
class DemoKeyframe:
    center_px: tuple[float, float]   # palm centre in the image [px]
    prof_px: float                   # |P9 − P0| [px]
    pinch_closed: bool = False
    active: bool = True              # activation pose (fingers up) or a fist
    visible: bool = True             # False: the hand leaves the view (tests of hand loss)
    move_s: float = 1.0              # time to get here from the previous keyframe
    hold_s: float = 0.5              # time to stay here
    flat: bool = False               # a flat hand (no finger depth): its drawing is an exact pinhole view


# -- the hand skeleton ----------------------------------------------------------------------
# Axes as MediaPipe's: x right, y down, z away from the camera (negative = nearer). A right
# hand, palm to the camera, fingers up. Lengths of an adult hand [m].
_FINGERS: dict[str, tuple[tuple[Landmark, Landmark, Landmark, Landmark], tuple[float, float], tuple[float, ...]]] = {
    # name: (MCP, PIP, DIP, TIP), MCP position (x, y) relative to the wrist, segment lengths
    "index": ((Landmark.INDEX_MCP, Landmark.INDEX_PIP, Landmark.INDEX_DIP, Landmark.INDEX_TIP),
              (-0.025, -0.088), (0.040, 0.024, 0.020)),
    "middle": ((Landmark.MIDDLE_MCP, Landmark.MIDDLE_PIP, Landmark.MIDDLE_DIP, Landmark.MIDDLE_TIP),
               (0.0, -0.092), (0.045, 0.027, 0.021)),
    "ring": ((Landmark.RING_MCP, Landmark.RING_PIP, Landmark.RING_DIP, Landmark.RING_TIP),
             (0.021, -0.086), (0.042, 0.026, 0.020)),
    "pinky": ((Landmark.PINKY_MCP, Landmark.PINKY_PIP, Landmark.PINKY_DIP, Landmark.PINKY_TIP),
              (0.039, -0.075), (0.033, 0.020, 0.018)),
}
_FULL_CURL_RAD = (math.radians(85), math.radians(100), math.radians(70))  # per joint, a fist
_SPREAD_RAD = {"index": -0.10, "middle": 0.0, "ring": 0.08, "pinky": 0.18}
_OPEN_CURL = 0.08
_INDEX_PINCH_CURL = 0.45


def _finger_points(mcp_xy: tuple[float, float], lengths: Sequence[float], curl: float, spread_rad: float) -> FloatArray:
    points = [np.array([mcp_xy[0], mcp_xy[1], 0.0])]
    angle = 0.0
    for length, full in zip(lengths, _FULL_CURL_RAD, strict=True):
        angle += curl * full
        # straight up when angle = 0; curling turns the segment towards the camera, then down
        direction = np.array([math.sin(spread_rad) * math.cos(angle), -math.cos(spread_rad) * math.cos(angle),
                              -math.sin(angle)])
        points.append(points[-1] + length * direction)
    return np.array(points)


def finger_chain_m(finger: str, curl: float, spread_scale: float = 1.0) -> FloatArray:
    """(4, 3) MCP, PIP, DIP, TIP of one of the skeleton's long fingers [m], wrist at the origin
    (before :func:`hand_skeleton_m` centres the hand). curl 0 straight .. 1 a fist's; the
    finger's sideways spread times ``spread_scale``. Other poses than the act's are built from it."""
    _, mcp_xy, lengths = _FINGERS[finger]
    return _finger_points(mcp_xy, lengths, float(curl), _SPREAD_RAD[finger] * float(spread_scale))


def hand_skeleton_m(pinch: float, activation: float) -> FloatArray:
    """(21, 3) landmarks [m], origin at the palm centre. pinch, activation in [0, 1]."""
    pinch = float(np.clip(pinch, 0.0, 1.0))
    activation = float(np.clip(activation, 0.0, 1.0))
    p = np.zeros((NUM_LANDMARKS, 3))
    p[Landmark.WRIST] = (0.0, 0.0, 0.0)
    other_curl = _OPEN_CURL + (1.0 - activation) * (1.0 - _OPEN_CURL)
    for name, (ids, mcp_xy, lengths) in _FINGERS.items():
        curl = _OPEN_CURL + pinch * (_INDEX_PINCH_CURL - _OPEN_CURL) if name == "index" else other_curl
        p[list(ids)] = _finger_points(mcp_xy, lengths, curl, _SPREAD_RAD[name])
    # thumb: open to the side, or its tip on the index tip
    p[Landmark.THUMB_CMC] = (-0.022, -0.022, -0.005)
    p[Landmark.THUMB_MCP] = (-0.045, -0.040, -0.012)
    open_ip, open_tip = np.array([-0.062, -0.060, -0.016]), np.array([-0.075, -0.078, -0.018])
    pinch_tip = p[Landmark.INDEX_TIP] + np.array([-0.004, 0.003, 0.002])
    pinch_ip = 0.5 * (p[Landmark.THUMB_MCP] + pinch_tip) + np.array([-0.012, 0.004, -0.004])
    p[Landmark.THUMB_IP] = (1.0 - pinch) * open_ip + pinch * pinch_ip
    p[Landmark.THUMB_TIP] = (1.0 - pinch) * open_tip + pinch * pinch_tip
    center = palm_center_px(p)   # mean of the palm points (works on any units)
    p[:, :2] -= center
    return p


def _prof_m(skeleton_m: FloatArray) -> float:
    return float(np.linalg.norm(skeleton_m[Landmark.MIDDLE_MCP] - skeleton_m[Landmark.WRIST]))


def _smoothstep(t: float) -> float:
    t = float(np.clip(t, 0.0, 1.0))
    return t * t * (3.0 - 2.0 * t)


@dataclass(frozen=True)
class DemoHandState:
    center_px: FloatArray
    prof_px: float
    pinch: float          # 0 open .. 1 closed
    activation: float     # 0 fist .. 1 fingers up
    visible: bool
    flat: bool = False


class DemoHand:
    """Plays a script; gives the hand's landmarks and a drawn frame at any script time."""

    def __init__(self, script: Sequence[DemoKeyframe] | None = None, image_size: tuple[int, int] = (640, 480),
                 handedness: str = "Right") -> None:
        self.script = list(script) if script is not None else default_demo_script(image_size=image_size)
        if not self.script:
            raise ValueError("a demo script needs at least one keyframe")
        self.image_size = image_size
        self.handedness = handedness
        # start time of each keyframe's move and of its hold
        self._starts: list[tuple[float, float]] = []
        t = 0.0
        for i, key in enumerate(self.script):
            move = key.move_s if i > 0 else 0.0
            self._starts.append((t, t + move))
            t += move + key.hold_s
        self.duration_s = t

    def state_at(self, t_s: float) -> DemoHandState:
        keys = self.script
        index = 0
        for i, (start, _) in enumerate(self._starts):
            if t_s >= start:
                index = i
        key = keys[index]
        start, hold_start = self._starts[index]
        prev = keys[index - 1] if index > 0 else key
        u = _smoothstep((t_s - start) / (hold_start - start)) if hold_start > start else 1.0
        a = np.array([*prev.center_px, prev.prof_px, float(prev.pinch_closed), float(prev.active)])
        b = np.array([*key.center_px, key.prof_px, float(key.pinch_closed), float(key.active)])
        v = (1.0 - u) * a + u * b
        visible = key.visible if u >= 0.5 else prev.visible
        flat = key.flat if u >= 0.5 else prev.flat
        return DemoHandState(v[:2], float(v[2]), float(v[3]), float(v[4]), visible, flat)

    def image_state_at(self, t_s: float) -> DemoHandState:
        """The hand in the picture at script time t (every demo hand tells it; this one is
        scripted in these terms)."""
        return self.state_at(t_s)

    def landmarks_at(self, t_s: float) -> tuple[FloatArray, FloatArray] | None:
        """(image_px (21, 3), world_m (21, 3)), or None where the hand is out of view."""
        s = self.state_at(t_s)
        if not s.visible:
            return None
        world_m = hand_skeleton_m(s.pinch, s.activation)
        if s.flat:
            # a plane facing the camera: the scaled drawing below is exactly what a pinhole
            # camera sees, so a pose estimate finds the wrist where the hand was placed
            world_m[:, 2] = 0.0
        scale_px_per_m = s.prof_px / _prof_m(world_m)
        image_px = world_m * scale_px_per_m
        image_px[:, :2] += s.center_px
        return image_px, world_m

    def observation_at(self, t_s: float, capture_time_s: float, frame_index: int = -1) -> HandObservation | None:
        landmarks = self.landmarks_at(t_s)
        if landmarks is None:
            return None
        image_px, world_m = landmarks
        return HandObservation(image_px, world_m, self.handedness, 1.0, capture_time_s, self.image_size, frame_index)

    def render(self, observation: HandObservation | None) -> BGRImage:
        """A preview frame: the hand's skeleton on a plain background."""
        return render_demo_frame(observation, self.image_size)


@functools.cache
def _caption_size_px(text: str) -> tuple[int, int]:
    """(width, height) of the caption [px]: the same for every frame."""
    import cv2

    size = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.6, 1)[0]
    return int(size[0]), int(size[1])


def render_demo_frame(observation: HandObservation | None, image_size: tuple[int, int]) -> BGRImage:
    """A demo hand's preview frame (any demo hand): its skeleton on a plain background."""
    import cv2

    w, h = image_size
    image = np.full((h, w, 3), (58, 52, 46), dtype=np.uint8)
    # top-right: the window's state overlay sits at the top-left of the preview, and its
    # getting-started guide over the bottom
    text_w, text_h = _caption_size_px("demo hand")
    cv2.putText(image, "demo hand", (w - text_w - 10, text_h + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                (200, 200, 200), 1, cv2.LINE_AA)
    if observation is None:
        return image
    pts = np.round(observation.image_px[:, :2]).astype(int)
    for a, b in HAND_CONNECTIONS:
        cv2.line(image, tuple(pts[a]), tuple(pts[b]), (220, 220, 220), 2, cv2.LINE_AA)
    for i, (x, y) in enumerate(pts):
        tip = i in (Landmark.THUMB_TIP, Landmark.INDEX_TIP)
        cv2.circle(image, (int(x), int(y)), 5 if tip else 4, (60, 90, 230) if tip else (80, 200, 120), -1,
                   cv2.LINE_AA)
    return image


# -- scripts --------------------------------------------------------------------------------
def demo_script_from_joint_targets(
    targets: Sequence[JointTarget],
    config: SeedBConfig | None = None,
    image_size: tuple[int, int] | None = None,
    lead_in_s: float = 1.0,
) -> list[DemoKeyframe]:
    """A script whose hand, mapped by Seed B, commands the given joint poses.

    The inverse of :class:`SeedBMapping`: each target's waist, shoulder and elbow become the
    hand centre and prof that map onto them (wrist_angle is fixed by the mapping and not
    acted out). A lead-in shows the first pose as a fist for ``lead_in_s`` so the arm starts
    moving only when the fingers come up.
    """
    mapping = SeedBMapping(config)
    size = image_size or mapping.config.image_size
    keys: list[DemoKeyframe] = []
    for target in targets:
        center, prof = mapping.features_for_joints(np.asarray(target.q_rad, dtype=float), size)
        keys.append(DemoKeyframe((float(center[0]), float(center[1])), prof, target.gripper_closed,
                                 target.active, True, target.move_s, target.hold_s))
    if keys and lead_in_s > 0:
        first = keys[0]
        keys.insert(0, DemoKeyframe(first.center_px, first.prof_px, False, False, True, 0.0, lead_in_s))
        keys[1] = DemoKeyframe(first.center_px, first.prof_px, first.pinch_closed, first.active, True,
                               max(first.move_s, 0.5), first.hold_s)
    return keys


def default_demo_script(image_size: tuple[int, int] = (640, 480)) -> list[DemoKeyframe]:
    """The demo hand's default act: Seed B's pick-and-place."""
    return demo_script_from_joint_targets(seed_b_pick_and_place_targets(), image_size=image_size)


# -- the calibration act ----------------------------------------------------------------------
def calibration_act_config(profile: RobotProfile, image_size: tuple[int, int] = (640, 480)) -> SeedBConfig:
    """The Seed-B ranges the demo hand calibrates with: each joint's whole range over the
    middle of the picture (so every prompt of any arm is a distinct, reachable place)."""
    from handteach.mapping.calibration import seed_b_joint_indices

    w, h = image_size
    waist, shoulder, elbow = seed_b_joint_indices(profile)
    lo, hi = profile.lower_rad, profile.upper_rad
    return SeedBConfig(
        image_size=(w, h),
        center_x_px=(0.12 * w, 0.88 * w), waist_rad=(float(hi[waist]), float(lo[waist])),
        prof_px=(70.0 * w / 640, 160.0 * w / 640), shoulder_rad=(float(lo[shoulder]), float(hi[shoulder])),
        center_y_px=(0.12 * h, 0.88 * h), elbow_rad=(float(hi[elbow]), float(lo[elbow])),
    )


def calibration_place(q_rad: FloatArray, profile: RobotProfile,
                      image_size: tuple[int, int] = (640, 480)) -> tuple[tuple[float, float], float]:
    """Where the demo hand holds still for a calibration prompt: (centre [px], prof [px])."""
    from handteach.mapping.calibration import seed_b_joint_indices

    q = np.asarray(q_rad, dtype=float)
    seed_q = q[seed_b_joint_indices(profile)]
    center, prof = SeedBMapping(calibration_act_config(profile, image_size)).features_for_joints(
        np.append(seed_q, 0.0), image_size)
    return (float(center[0]), float(center[1])), float(prof)


# -- the hand-space act: the wrist in 3D where the gripper is, through a known similarity ----------
DEMO_HAND_MID_CAM_M = (0.0, 0.04, 0.55)   # where the wrist is when the gripper is mid-workspace
DEMO_HAND_SPREAD_M = 0.2                  # the hand moves over at most this much at the hand-space prompts
DEMO_HAND_YAW_DEG = 15.0                  # not axis-aligned: a fit must find the rotation, not assume it


def demo_hand_space(profile: RobotProfile) -> WorkspaceTransform:
    """The camera → workspace similarity the demo hand follows at the hand-space prompts: a
    camera behind the hand looking along the arm's x (turned by ``DEMO_HAND_YAW_DEG``), a
    scale that keeps the hand within ``DEMO_HAND_SPREAD_M``, the middle of the prompts' grippers
    at ``DEMO_HAND_MID_CAM_M``. Fixed per arm: a calibration with the demo hand must recover it."""
    from handteach.mapping.calibration import hand_space_prompts
    from handteach.robot.kinematics import RobotModel

    model = RobotModel(profile)
    ee_m = np.array([model.frame_position(p.q_rad) for p in hand_space_prompts(profile)])
    extent_m = float(np.max(ee_m.max(axis=0) - ee_m.min(axis=0)))
    scale = max(extent_m / DEMO_HAND_SPREAD_M, 0.1)
    optical_to_base = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    yaw = math.radians(DEMO_HAND_YAW_DEG)
    Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    R = Rz @ optical_to_base
    t = ee_m.mean(axis=0) - scale * R @ np.asarray(DEMO_HAND_MID_CAM_M)
    return WorkspaceTransform(R, t, scale)


def hand_space_place(q_rad: FloatArray, profile: RobotProfile, image_size: tuple[int, int] = (640, 480),
                     space: WorkspaceTransform | None = None) -> tuple[tuple[float, float], float]:
    """Where the (flat) demo hand holds still for a hand-space prompt: (centre [px], prof [px])
    such that a 60° pinhole camera sees its wrist at ``space``'s preimage of the prompted
    gripper. The pose estimator's default camera is that camera."""
    from handteach.hand.pose import CameraIntrinsics
    from handteach.robot.kinematics import RobotModel

    space = space or demo_hand_space(profile)
    ee_m = RobotModel(profile).frame_position(np.asarray(q_rad, dtype=float))
    wrist_cam_m = space.R_cam_to_base.T @ (ee_m - space.t_base_m) / space.scale
    if wrist_cam_m[2] <= 0.05:
        raise ValueError(f"the hand-space place of this pose is behind the camera ({wrist_cam_m[2]:.2f} m)")
    camera = CameraIntrinsics.from_fov(image_size)
    skeleton_m = hand_skeleton_m(0.0, 1.0)
    px_per_m = camera.fx_px / float(wrist_cam_m[2])
    wrist_px = camera.project(wrist_cam_m[None, :])[0]
    center = wrist_px - px_per_m * skeleton_m[Landmark.WRIST, :2]
    return (float(center[0]), float(center[1])), px_per_m * _prof_m(skeleton_m)


def demo_place(prompt: CalibrationPrompt, profile: RobotProfile,
               image_size: tuple[int, int] = (640, 480)) -> tuple[tuple[float, float], float, bool]:
    """Where the demo hand holds still for any calibration prompt: (centre, prof, flat)."""
    if prompt.hand_space:
        center, prof = hand_space_place(prompt.q_rad, profile, image_size)
        return center, prof, True
    center, prof = calibration_place(prompt.q_rad, profile, image_size)
    return center, prof, False
