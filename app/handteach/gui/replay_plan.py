"""How P plays the selected demonstration now: adapted to where the arm's pose source sees the
objects, as recorded (adaptation off, no poses, nothing grasped to adapt to), or refused (no pose,
an old one, a step out of reach). The inverse kinematics of every step is no GUI work: this runs
on the control worker's thread."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from handteach.devices.base import Device

if TYPE_CHECKING:
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.object_pose import ObjectPoseReading, ObjectPoseSource
    from handteach.robot.scene import Scene
    from handteach.teach.adapt import AdaptedDemonstration
    from handteach.teach.demonstration import Demonstration

FloatArray = NDArray[np.float64]
MAX_POSE_AGE_S = 1.0   # as `handteach play --adapt`: an older pose is a refusal, never a replay to where a part was
# an object moved by less than this since the last adaptation: that adaptation still holds
UNMOVED_M = 0.001
UNTURNED_RAD = np.radians(0.5)


@dataclass(frozen=True)
class ReplayPlan:
    demo: Demonstration                      # what P replays
    note: str                                # how, for the operator ("adapted (…)", "as recorded (…)")
    adapted: AdaptedDemonstration | None = None
    scene_now: Scene | None = None           # the scene as it stands now (adapted replays: their preflight)
    refused: str | None = None               # why P must not move the arm (the adaptation was refused)
    # a simulator puts the parts back where they were placed before the replay (its first step's poses)
    restore_objects: bool = False


class ReplayPlanner:
    """The connected arm's pose source, scene and kinematic model, kept for as long as it is connected."""

    def __init__(self, device: Device) -> None:
        from handteach.devices.sim_object_poses import object_pose_source
        from handteach.robot.kinematics import RobotModel
        from handteach.robot.scene import load_scene

        self.device = device
        scene: Scene | None = getattr(device, "scene", None)
        if scene is None:
            try:
                scene = load_scene(device.profile.default_scene)
            except (FileNotFoundError, ValueError):
                scene = None
        self.scene = scene
        # asked once: a ROS arm subscribes its object topics now, so poses have arrived by the first P
        self.source: ObjectPoseSource | None = object_pose_source(device, scene) if scene is not None else None
        self._model: RobotModel | None = None
        # the last adaptation and the poses it was made for: P right after the preview reuses it
        self._last: tuple[Demonstration, dict[str, ObjectPoseReading], ReplayPlan] | None = None
        try:
            self._model = RobotModel(device.profile)
        except Exception:
            self._model = None    # no kinematic model of this arm: nothing can be adapted

    @property
    def poses_known(self) -> bool:
        """Whether this arm tells where the objects are (a simulator; a ROS arm with pose topics)."""
        source = self.source
        if source is None or self._model is None or self.scene is None or not self.scene.graspables:
            return False
        return getattr(source, "topics", None) != {}   # a ROS arm whose profile names no pose topic

    def plan(self, demo: Demonstration, adapt: bool, wait_s: float = MAX_POSE_AGE_S) -> ReplayPlan:
        if not adapt:
            return ReplayPlan(demo, "as recorded (adaptation off)")
        if not self.poses_known:
            return ReplayPlan(demo, "as recorded (this arm gives no object poses)")
        from handteach.teach.adapt import AdaptError, NoGraspError, adapt_to_source, find_segments

        model, scene, source = self._model, self.scene, self.source
        assert model is not None and scene is not None and source is not None
        try:
            find_segments(demo, model, scene)
        except NoGraspError as exc:
            return ReplayPlan(demo, f"as recorded ({exc.short})")
        except AdaptError:
            return ReplayPlan(demo, "as recorded (it never grasps: nothing to adapt to the objects)")
        source = self._source_now(source)
        last = self._last
        if last is not None and last[0] is demo and self._unmoved(source, last[1]):
            return last[2]
        poses_before = source.poses()
        try:
            adapted, scene_now = adapt_to_source(demo, self.device.profile, scene, source, MAX_POSE_AGE_S,
                                                 model=model, wait_s=wait_s)
        except ValueError as exc:     # AdaptError, ObjectPoseError: no pose, an old one, out of reach
            self._last = None
            return ReplayPlan(demo, "", refused=str(exc))
        to_play, restore = adapted.demo, False
        if source is not self.source:
            to_play, restore = self._starting_from(adapted.demo, poses_before, scene), True
        plan = ReplayPlan(to_play, f"adapted ({adapted.describe()})", adapted, scene_now, restore_objects=restore)
        self._last = (demo, poses_before, plan)
        return plan

    def _source_now(self, source: ObjectPoseSource) -> ObjectPoseSource:
        """A simulator: where the parts were placed (the scene, then every reset_object), not where the
        arm left them. Right after teaching, the cube stands where the demonstration put it down;
        adapted to that, a replay would pick it from the destination. As a plain replay puts the
        parts back where the demonstration found them, an adapted one puts them back where they
        were placed and adapts to that."""
        from handteach.robot.object_pose import FixedObjectPoses

        placed = getattr(self.device, "placed_object_poses", None)
        if not (self.device.simulated and callable(placed)):
            return source
        fixed = FixedObjectPoses(placed())
        fixed.name = "the simulator's placement"
        return fixed

    @staticmethod
    def _starting_from(demo: Demonstration, placed: dict[str, ObjectPoseReading], scene: Scene) -> Demonstration:
        """demo whose first step holds the movable parts' placed poses: the player puts them back there
        before every cycle (L included)."""
        from dataclasses import replace

        from handteach.teach.demonstration import Demonstration, ObjectPose

        movable = {obj.name for obj in scene.objects if obj.mass_kg > 0}
        objects = {name: ObjectPose(np.asarray(r.position_m, dtype=float), np.asarray(r.quaternion_xyzw, dtype=float))
                   for name, r in placed.items() if name in movable}
        steps = list(demo.steps)
        steps[0] = replace(steps[0], objects=objects)
        return Demonstration(demo.info, steps)

    def _unmoved(self, source: ObjectPoseSource, then: dict[str, ObjectPoseReading]) -> bool:
        """Every object still where it was (within UNMOVED_M, UNTURNED_RAD) and its pose fresh."""
        now = source.poses()
        clock_s = source.now_s()
        for name, before in then.items():
            reading = now.get(name)
            if reading is None or clock_s - reading.stamp_s > MAX_POSE_AGE_S:
                return False
            turned = abs((reading.yaw_rad - before.yaw_rad + np.pi) % (2 * np.pi) - np.pi)
            if np.linalg.norm(np.asarray(reading.position_m) - np.asarray(before.position_m)) > UNMOVED_M \
                    or turned > UNTURNED_RAD:
                return False
        return bool(then)
