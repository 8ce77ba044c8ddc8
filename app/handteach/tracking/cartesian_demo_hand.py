"""A demo hand that moves its wrist along a Cartesian path, seen by a pinhole camera.

The Seed-B demo hand acts out joint poses through the inverse of the joint mapping. An arm
driven through the Cartesian mapping follows the wrist's motion in the camera frame mapped
by the workspace transform and the clutch, so this hand places its skeleton in front of a
pinhole camera (the pose estimator's default intrinsics) at the wrist position whose mapped
motion takes the tool along the planned path: ``p_cam = p_cam0 + R^T (p_tool - p_tool0) / s``.
The palm faces the camera throughout, so the tool keeps the orientation it had when the
clutch engaged. The pose estimator's PnP recovers the placed wrist exactly.

Given where the arm's tool is (``arm_tool_m``), the hand also watches the arm as an operator
does: the live loop re-anchors the clutch wherever the arm stands after each hold (on a busy
machine its watchdog holds the arm when a control step runs late), and an act played blind
would carry every such shift on as an offset. The hand compares the arm with where the act
had the tool a moment ago (the arm follows a hand that lags), and moves to make up for part of
the difference, within a bound.

``pick_and_place_act`` builds the act of a scene's pick-and-place for any arm, from where
the arm stands; a :class:`PickAndPlaceActPlan` holds what it needs, so that one thread can
choose the act and another (the one that plays it) build it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from handteach.hand.features import palm_center_px, prof_px
from handteach.hand.landmarks import HandObservation, Landmark
from handteach.hand.pose import CameraIntrinsics
from handteach.mapping.workspace import WorkspaceTransform
from handteach.robot.kinematics import RobotModel
from handteach.robot.pick_place import CartesianTarget, cartesian_pick_and_place_targets
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene
from handteach.tracking.demo_hand import BGRImage, DemoHandState, hand_skeleton_m, render_demo_frame

FloatArray = NDArray[np.float64]
DEFAULT_WRIST_START_CAM_M = (0.0, -0.04, 0.7)
# the share of the picture kept free on every side when the act is fitted into view
VIEW_MARGIN = 0.06
# The act at 3/4 of the validation's pace: about 15 s like the PX100's Seed-B act (``handteach
# record`` plays it so too)
ACT_TIME_SCALE = 0.75
# watching the arm: the share of the arm's miss made up per second; how far the arm following
# the hand lags behind it (it is judged against where the act was that long ago); and the most
# the hand makes up for (a stopped or stuck arm must not send the hand out of the picture: the
# view's margin and the tracker's own slack past the border cover this much at a scale of 1)
WATCH_GAIN_PER_S = 1.5
ARM_LAG_S = 0.5
MAX_CORRECTION_M = 0.1
ARM_AT_START_RAD = 0.01   # an arm this close to the act's start pose need not be waited for


def _smoothstep(u: float) -> float:
    u = float(np.clip(u, 0.0, 1.0))
    return u * u * (3.0 - 2.0 * u)


@dataclass(frozen=True)
class _Key:
    tool_m: FloatArray
    pinch: float
    activation: float
    move_s: float
    hold_s: float


class CartesianDemoHand:
    """Plays a Cartesian tool path as hand landmarks (``observation_at`` like :class:`DemoHand`)."""

    def __init__(self, targets: Sequence[CartesianTarget], tool_start_m: FloatArray,
                 transform: WorkspaceTransform,
                 wrist_start_cam_m: FloatArray | tuple[float, float, float] = DEFAULT_WRIST_START_CAM_M,
                 image_size: tuple[int, int] = (640, 480), intrinsics: CameraIntrinsics | None = None,
                 lead_in_s: float = 1.0, handedness: str = "Right",
                 arm_tool_m: Callable[[], FloatArray | None] | None = None, fingers_up_hold_s: float = 0.3) -> None:
        if not targets:
            raise ValueError("a Cartesian demo needs at least one target")
        self.transform = transform
        self.image_size = image_size
        self.intrinsics = intrinsics or CameraIntrinsics.from_fov(image_size)
        self.handedness = handedness
        self.tool_start_m = np.asarray(tool_start_m, dtype=float).reshape(3)
        self.wrist_start_cam_m = np.asarray(wrist_start_cam_m, dtype=float).reshape(3)
        start = self.tool_start_m
        # a fist where the clutch will engage, then the fingers come up: the arm starts still
        keys = [_Key(start, 0.0, 0.0, 0.0, lead_in_s), _Key(start, 0.0, 1.0, 0.5, fingers_up_hold_s)]
        keys += [_Key(np.asarray(t.position_m, dtype=float), float(t.gripper_closed), float(t.active),
                      t.move_s, t.hold_s) for t in targets]
        self._keys = keys
        self._starts: list[float] = []
        t = 0.0
        for i, key in enumerate(keys):
            t += key.move_s if i > 0 else 0.0
            self._starts.append(t)        # the moment this key is reached
            t += key.hold_s
        self.duration_s = t
        # watching the arm (on the thread that plays the act): the tool offset the hand adds
        self._arm_tool_m = arm_tool_m
        self.correction_m = np.zeros(3)
        self._watched_t_s: float | None = None
        self._watched_arm_m: FloatArray | None = None

    def wrist_cam_m(self, tool_m: FloatArray) -> FloatArray:
        """The wrist position (camera frame) whose mapped motion puts the tool at ``tool_m``."""
        tf = self.transform
        return self.wrist_start_cam_m + tf.R_cam_to_base.T @ (np.asarray(tool_m, dtype=float) - self.tool_start_m) \
            / tf.scale

    def _key_index(self, t_s: float) -> int:
        """The key the hand moves to (or holds at) at script time t."""
        index = 0
        for i, reached in enumerate(self._starts):
            if t_s >= reached - self._keys[i].move_s:
                index = i
        return index

    def state_at(self, t_s: float) -> tuple[FloatArray, float, float]:
        """(tool position [m], pinch 0..1, activation 0..1) at script time t, as planned."""
        keys = self._keys
        index = self._key_index(t_s)
        key = keys[index]
        prev = keys[index - 1] if index > 0 else key
        begin = self._starts[index] - key.move_s
        u = _smoothstep((t_s - begin) / key.move_s) if key.move_s > 0 else 1.0
        tool = (1.0 - u) * prev.tool_m + u * key.tool_m
        return tool, (1.0 - u) * prev.pinch + u * key.pinch, (1.0 - u) * prev.activation + u * key.activation

    def image_state_at(self, t_s: float) -> DemoHandState:
        """The hand in the picture at script time t, as the Seed-B demo hand describes its own
        (palm centre, |P9 - P0|): where a hand directed elsewhere starts from."""
        image_px, _ = self.landmarks_at(t_s)
        _, pinch, activation = self.state_at(t_s)
        return DemoHandState(palm_center_px(image_px), prof_px(image_px), pinch, activation, True)

    def landmarks_at(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """(image_px (21, 3), world_m (21, 3)) of the hand at script time t."""
        tool, pinch, activation = self.state_at(t_s)
        world_m = hand_skeleton_m(pinch, activation)
        points_cam = world_m - world_m[Landmark.WRIST] + self.wrist_cam_m(tool + self.correction_m)
        K = self.intrinsics
        image_px = np.empty_like(points_cam)
        image_px[:, :2] = K.project(points_cam)
        wrist_z = points_cam[Landmark.WRIST, 2]
        # MediaPipe's z: depth relative to the wrist, in about the x pixel scale
        image_px[:, 2] = (points_cam[:, 2] - wrist_z) * K.fx_px / wrist_z
        return image_px, world_m

    def watch_arm(self, t_s: float) -> None:
        """Look at the arm at script time t (once a frame): while the fingers are up (past the
        lead-in, before the closing fist), make up part of where the arm stands off the act's
        tool position of ``ARM_LAG_S`` ago."""
        if self._arm_tool_m is None:
            return
        last_t = self._watched_t_s
        if last_t is None or t_s < last_t:   # the act began again: it starts from the plan
            self.correction_m = np.zeros(3)
            self._watched_arm_m = None
            last_t = t_s
        self._watched_t_s = t_s
        try:
            arm = self._arm_tool_m()
        except Exception:   # the arm went away: the act plays on as planned
            arm = None
        arm_m = None if arm is None else np.asarray(arm, dtype=float).reshape(3)
        last_arm_m, self._watched_arm_m = self._watched_arm_m, arm_m
        dt = t_s - last_t
        index = self._key_index(max(t_s - ARM_LAG_S, 0.0))
        # keys 0 and 1 are the lead-in: the clutch engages there, wherever the arm is
        if arm_m is None or last_arm_m is None or dt <= 0 or index < 2 or self._keys[index].activation < 1.0 \
                or self._keys[self._key_index(t_s)].activation < 1.0:
            return
        planned_m, _, _ = self.state_at(t_s - ARM_LAG_S)
        correction = self.correction_m + min(WATCH_GAIN_PER_S * dt, 1.0) * (planned_m - arm_m)
        size = float(np.linalg.norm(correction))
        self.correction_m = correction if size <= MAX_CORRECTION_M else correction * (MAX_CORRECTION_M / size)

    def observation_at(self, t_s: float, capture_time_s: float, frame_index: int = -1) -> HandObservation:
        self.watch_arm(t_s)
        image_px, world_m = self.landmarks_at(t_s)
        return HandObservation(image_px, world_m, self.handedness, 1.0, capture_time_s, self.image_size, frame_index)

    def render(self, observation: HandObservation | None) -> BGRImage:
        """A preview frame: the hand's skeleton as the camera sees it."""
        return render_demo_frame(observation, self.image_size)


def has_pick_and_place(scene: Scene | None) -> bool:
    """A scene the Cartesian act fits: a cube to pick and a target to put it on."""
    return scene is not None and scene.target is not None and any(o.name == "cube" for o in scene.graspables)


def wrist_start_in_view(targets: Sequence[CartesianTarget], tool_start_m: FloatArray,
                        transform: WorkspaceTransform, intrinsics: CameraIntrinsics,
                        margin: float = VIEW_MARGIN, max_depth_m: float = 3.0) -> FloatArray:
    """A wrist start (camera frame) from which the whole act stays in the picture.

    The act's wrist travels the tool's path divided by the motion scale: at a scale of 1 (the
    uncalibrated mapping) that is the arm's own reach, more than a camera sees at arm's
    length. The path is centred in the view and moved away until every landmark of every
    pose lies inside the picture with ``margin`` to spare (a landmark outside it makes the
    observation invalid, and the arm holds)."""
    tool_start = np.asarray(tool_start_m, dtype=float).reshape(3)
    R_base_to_cam = transform.R_cam_to_base.T
    # every pose's landmarks relative to the wrist's start, camera frame
    poses = [(tool_start, 0.0, 1.0)] + [(np.asarray(t.position_m, dtype=float), float(t.gripper_closed),
                                         float(t.active)) for t in targets]
    points = []
    for tool_m, pinch, activation in poses:
        skeleton = hand_skeleton_m(pinch, activation)
        points.append(skeleton - skeleton[Landmark.WRIST] + R_base_to_cam @ (tool_m - tool_start) / transform.scale)
    offsets = np.concatenate(points)
    centre_xy = 0.5 * (offsets[:, :2].min(axis=0) + offsets[:, :2].max(axis=0))
    w, h = intrinsics.image_size
    low = np.array([margin * w, margin * h])
    high = np.array([(1.0 - margin) * w, (1.0 - margin) * h])
    near_z = -float(offsets[:, 2].min()) + 0.2    # every landmark at least 20 cm in front of the camera
    depth = max(float(DEFAULT_WRIST_START_CAM_M[2]), near_z)
    while True:
        start = np.array([-centre_xy[0], -centre_xy[1], depth])
        px = intrinsics.project(offsets + start)
        if (np.all(px >= low) and np.all(px <= high)) or depth >= max_depth_m:
            return start
        depth += 0.05


def pick_and_place_act(robot: RobotModel, scene: Scene, q_start_rad: FloatArray,
                       transform: WorkspaceTransform, image_size: tuple[int, int] = (640, 480),
                       time_scale: float = 1.0, lead_in_s: float = 1.0, fit_in_view: bool = False,
                       return_to_start: bool = False, arm_q_rad: Callable[[], FloatArray] | None = None,
                       fingers_up_hold_s: float = 0.3) -> CartesianDemoHand:
    """The hand that acts out the scene's pick-and-place (its cube onto its target) through the
    Cartesian mapping, for an arm that stands at ``q_start_rad`` when the clutch engages.
    ``time_scale`` stretches (> 1) or quickens (< 1) every move and hold of the act.
    ``fit_in_view``: the wrist starts where the whole act stays in the picture (else at
    ``DEFAULT_WRIST_START_CAM_M``). ``return_to_start``: the hand brings the tool back to
    where it started before the closing fist, so a looped act starts each time from where
    the arm is. ``arm_q_rad``: where the arm's joints are now; given, the hand watches the
    arm (see the module's note). ``fingers_up_hold_s``: how long the hand stays still once its
    fingers are up, before the first move.

    Raises KeyError / ValueError for a scene without a cube or a target."""
    if not time_scale > 0:
        raise ValueError(f"time_scale must be positive, not {time_scale}")
    tool_start_m = robot.frame_pose(np.asarray(q_start_rad, dtype=float))[:3, 3]
    targets = cartesian_pick_and_place_targets(scene)
    if return_to_start:
        start = (float(tool_start_m[0]), float(tool_start_m[1]), float(tool_start_m[2]))
        closing_fist = targets[-1]
        targets = [*targets[:-1], CartesianTarget(start, False, 2.0, 0.5), replace(closing_fist, position_m=start)]
    targets = [replace(t, move_s=t.move_s * time_scale, hold_s=t.hold_s * time_scale) for t in targets]
    intrinsics = CameraIntrinsics.from_fov(image_size)
    wrist_start = (wrist_start_in_view(targets, tool_start_m, transform, intrinsics) if fit_in_view
                   else DEFAULT_WRIST_START_CAM_M)
    arm_tool_m = None
    if arm_q_rad is not None:
        def arm_tool_m() -> FloatArray:
            return robot.frame_pose(np.asarray(arm_q_rad(), dtype=float))[:3, 3]
    return CartesianDemoHand(targets, tool_start_m, transform, wrist_start, image_size, intrinsics,
                             lead_in_s=lead_in_s, arm_tool_m=arm_tool_m, fingers_up_hold_s=fingers_up_hold_s)


@dataclass(frozen=True)
class PickAndPlaceActPlan:
    """What the demo hand needs to act out an arm's pick-and-place through the Cartesian mapping.

    Cheap to make (the window chooses it on its own thread); :meth:`build` loads the arm's
    kinematic model and plans the act, on the thread that plays it.
    """

    profile: RobotProfile
    scene: Scene
    q_start_rad: FloatArray               # where the arm stands when the fingers come up
    transform: WorkspaceTransform         # the one the Cartesian mapping maps the hand with
    time_scale: float = ACT_TIME_SCALE
    lead_in_s: float = 1.0                # the fist before the fingers come up [s]
    # the longer fist while the arm still makes its way to q_start_rad (the window homes a new arm)
    lead_in_to_start_s: float = 1.0
    # the act runs again and again in a window: each run starts from where the last one ended
    return_to_start: bool = True
    fit_in_view: bool = True
    # where the arm's joints are now (read on the playing thread): the hand watches the arm
    arm_q_rad: Callable[[], FloatArray] | None = None
    # the clutch engages as the fingers come up: in a window the arm sets off at once, so a
    # recording begun there shows motion from its first second
    fingers_up_hold_s: float = 0.0

    def build(self, image_size: tuple[int, int]) -> CartesianDemoHand:
        lead_in_s = self.lead_in_s
        if self.arm_q_rad is not None:
            try:
                q_now = np.asarray(self.arm_q_rad(), dtype=float)
                away = q_now.shape != np.shape(self.q_start_rad) or \
                    float(np.max(np.abs(q_now - self.q_start_rad))) > ARM_AT_START_RAD
            except Exception:   # the arm's state cannot be read: allow for its way there
                away = True
            if away:
                lead_in_s = max(lead_in_s, self.lead_in_to_start_s)
        return pick_and_place_act(RobotModel(self.profile), self.scene, self.q_start_rad, self.transform,
                                  image_size, self.time_scale, lead_in_s, self.fit_in_view,
                                  self.return_to_start, self.arm_q_rad, self.fingers_up_hold_s)
