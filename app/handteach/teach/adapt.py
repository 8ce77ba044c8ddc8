"""The adapted replay: a demonstration moved to where the objects are now.

As MimicGen does it (object-centric segments): the demonstration is cut at its grasp and its
release (the recorded grasp modes, else the gripper's close and open events). The segment that
ends in the grasp is re-expressed in the frame of the object it grasps, the segment that ends
in the release in the frame of the destination, ``T_ee_new = T_obj_now · T_obj_then⁻¹ · T_ee_then``;
the moves are planar (a shift on the table and a turn about the vertical, as parts stand on a
table), and each segment's share of them is blended in over the part of it away from the object,
so the motion stays smooth and the last approach to the object and to the destination is the
recorded one. The joint path comes from the arm's own inverse kinematics: the PincherX-100's four
joints keep the recorded position and tool pitch (its waist sets the yaw), the Panda the full pose
with the grasp's yaw turned with the object's (by the smallest turn its symmetry allows).

A pose that cannot be reached is refused by name with the step and how far out of reach it is;
the adapted demonstration then goes through the same preflight as any replay.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from handteach.robot.ik import solve_ik, solve_pose_ik
from handteach.robot.kinematics import RobotModel, pitch_of
from handteach.robot.object_pose import ObjectPoseReading, ObjectPoseSource, wait_for_fresh_poses
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene, SceneObject
from handteach.teach.demonstration import Demonstration, DemoStep, FloatArray


class AdaptError(ValueError):
    """The demonstration cannot be adapted (no grasp in it, an object unknown, a pose out of reach)."""


class NoGraspError(AdaptError):
    """The recording holds no grasp to adapt: it never grasps, or it starts with the part already held
    (recorded from the middle of a pick-and-place). ``short`` says which, for a status line."""

    def __init__(self, message: str, short: str) -> None:
        super().__init__(message)
        self.short = short


@dataclass(frozen=True)
class AdaptOptions:
    # an adapted pose the arm misses by more than this is out of reach (the replay is refused)
    max_reach_error_m: float = 0.004
    max_rotation_error_rad: float = 0.05      # the Panda's full pose
    # the approach to the grasp takes on the object's move over this first share of it (away from
    # the object); the rest of it, the last approach, moves with the object in full
    blend_share: float = 0.5
    # the transport hands over from the object's move to the destination's between these shares
    # of it: the lift off the support and the last approach to the destination stay as recorded
    transport_blend: tuple[float, float] = (0.2, 0.7)
    # objects whose shape repeats when turned by this much [rad] (a cube: a quarter turn; a
    # disc-shaped destination: any turn, so it moves only)
    box_symmetry_rad: float = np.pi / 2
    # a 4-joint arm that grasped a turned part further back holds it further out once its fingers
    # have squared it up: the pull-back times this while it carries and sets the part down. Measured
    # in the simulator on 22 cubes turned 25–45° against the PX100's fingers: 1.0 left them 7.4 mm
    # from the destination on average, 2.0 4.6 mm (all within the 1 cm tolerance)
    carried_pull_back_share: float = 2.0


@dataclass(frozen=True)
class PlanarMove:
    """A part's move on the table: turned by yaw_rad about its own vertical axis through pivot_m,
    then shifted by shift_m."""

    pivot_m: FloatArray
    shift_m: FloatArray
    yaw_rad: float

    @classmethod
    def identity(cls) -> PlanarMove:
        return cls(np.zeros(3), np.zeros(3), 0.0)

    def apply_point(self, p: FloatArray, share: float = 1.0) -> FloatArray:
        c, s = np.cos(share * self.yaw_rad), np.sin(share * self.yaw_rad)
        d = np.asarray(p, dtype=float) - self.pivot_m
        return np.asarray(self.pivot_m + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])
                          + share * self.shift_m)


def rotation_about_z(yaw_rad: float) -> FloatArray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def smallest_turn(yaw_rad: float, symmetry_rad: float) -> float:
    """yaw reduced to the turn of least size that gives the same shape (±symmetry/2)."""
    return float((yaw_rad + symmetry_rad / 2) % symmetry_rad - symmetry_rad / 2)


def planar_move(then: ObjectPoseReading, now: ObjectPoseReading, symmetry_rad: float | None) -> PlanarMove:
    """The move that takes an object from its pose then to its pose now (symmetry None: it turns freely)."""
    yaw = 0.0 if symmetry_rad is None else smallest_turn(now.yaw_rad - then.yaw_rad, symmetry_rad)
    return PlanarMove(np.asarray(then.position_m, dtype=float),
                      np.asarray(now.position_m, dtype=float) - np.asarray(then.position_m, dtype=float), yaw)


@dataclass(frozen=True)
class Segments:
    """Where the demonstration grasps and releases (step indices) and the object it carries."""

    grasp_index: int
    release_index: int | None     # None: it never lets go
    object_name: str


@dataclass
class AdaptedDemonstration:
    demo: Demonstration                       # the steps to replay (joints solved for the new poses)
    segments: Segments
    target_name: str | None
    object_move: PlanarMove
    target_move: PlanarMove
    max_reach_error_m: float = 0.0
    ee_path_m: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))   # the adapted path, base frame
    object_turn_rad: float = 0.0              # how far the object turned (by its symmetry's least turn)

    def describe(self) -> str:
        o, t = self.object_move, self.target_move
        text = (f"'{self.segments.object_name}' moved {np.linalg.norm(o.shift_m[:2]) * 1000:.0f} mm and turned "
                f"{int(round(np.degrees(self.object_turn_rad))) or 0:+d}°")   # never "-0°"
        if self.target_name is not None:
            text += f", '{self.target_name}' moved {np.linalg.norm(t.shift_m[:2]) * 1000:.0f} mm"
        return text


def find_segments(demo: Demonstration, model: RobotModel, scene: Scene) -> Segments:
    """The grasp and release steps (modes, else gripper events) and the object grasped."""
    steps = demo.steps
    grasp = release = None
    modes = [s.mode for s in steps]
    if any(m is not None for m in modes):
        # a grasp mode from the first step on is a grasp made before the recording began
        grasp = next((i for i in range(1, len(modes)) if modes[i] == "grasp" and modes[i - 1] != "grasp"), None)
        if grasp is not None:
            release = next((i for i in range(grasp, len(steps)) if modes[i] == "release"), None)
    if grasp is None:
        # the gripper closing during the recording (closed from the first step: the part was held already)
        grasp = next((i for i in range(1, len(steps)) if steps[i].gripper_closed and not steps[i - 1].gripper_closed),
                     None)
        if grasp is not None:
            release = next((i for i in range(grasp + 1, len(steps))
                            if not steps[i].gripper_closed and steps[i - 1].gripper_closed), None)
    if grasp is None and steps and (steps[0].gripper_closed or modes[0] in ("grasp", "transport")):
        raise NoGraspError("the recording starts with the part already held (the gripper closed from its first "
                           "step) and grasps nothing after: there is no grasp in it to adapt to the objects",
                           "it starts holding the part: no grasp to adapt")
    if grasp is None:
        raise NoGraspError("the demonstration never grasps (no grasp mode, the gripper never closes): "
                           "there is nothing to adapt to the objects",
                           "it never grasps: nothing to adapt to the objects")
    return Segments(grasp, release, _object_at_grasp(demo, grasp, model, scene))


def _object_at_grasp(demo: Demonstration, grasp: int, model: RobotModel, scene: Scene) -> str:
    """The graspable object nearest the gripper when it closed (its recorded pose, else the scene's)."""
    graspables = scene.graspables
    if not graspables:
        raise AdaptError(f"scene '{scene.name}' has no graspable object to adapt to")
    ee = model.frame_position(demo.steps[grasp].q_rad)
    recorded = demo.steps[grasp].objects

    def distance(obj: SceneObject) -> float:
        position = recorded[obj.name].position_m if obj.name in recorded else np.asarray(obj.position_m)
        return float(np.linalg.norm(np.asarray(position) - ee))

    return min(graspables, key=distance).name


def poses_then(demo: Demonstration, segments: Segments, scene: Scene) -> dict[str, ObjectPoseReading]:
    """Where the grasped object stood when it was grasped, and the destination when it was released:
    the recording's own poses where it has them, else the scene file's."""
    def from_scene(obj: SceneObject) -> ObjectPoseReading:
        half = obj.yaw_rad / 2
        return ObjectPoseReading(np.asarray(obj.position_m, dtype=float),
                                 np.array([0.0, 0.0, np.sin(half), np.cos(half)]), 0.0, source="scene")

    then: dict[str, ObjectPoseReading] = {}
    name = segments.object_name
    # the pose at the grasp's first step: before the fingers closed on it
    recorded = demo.steps[segments.grasp_index].objects.get(name)
    then[name] = (ObjectPoseReading(recorded.position_m, recorded.quaternion_xyzw, 0.0, source="recording")
                  if recorded is not None else from_scene(scene.get(name)))
    target = scene.target
    if target is not None:
        then[target.name] = from_scene(target)
    return then


def segment_share(t_s: float, start_s: float, end_s: float, from_share: float, to_share: float) -> float:
    """0 until from_share of the segment [start_s, end_s], 1 from to_share of it on (smoothstep between)."""
    duration = max(end_s - start_s, 1e-9)
    x = float(np.clip(((t_s - start_s) / duration - from_share) / max(to_share - from_share, 1e-9), 0.0, 1.0))
    return x * x * (3.0 - 2.0 * x)


def adapt_demonstration(demo: Demonstration, profile: RobotProfile, scene: Scene,
                        poses_now: dict[str, ObjectPoseReading],
                        options: AdaptOptions | None = None,
                        model: RobotModel | None = None) -> AdaptedDemonstration:
    """The demonstration moved with its object and its destination to their poses now.

    poses_now must hold the grasped object (and the destination, where the scene has one; absent,
    it stays where it was)."""
    options = options or AdaptOptions()
    model = model or RobotModel(profile)
    if demo.info.robot != profile.name:
        raise AdaptError(f"recorded for {demo.info.robot}, this arm is {profile.name}")
    segments = find_segments(demo, model, scene)
    then = poses_then(demo, segments, scene)
    name = segments.object_name
    if name not in poses_now:
        raise AdaptError(f"no pose for '{name}' now: the replay cannot adapt to it")
    object_move = planar_move(then[name], poses_now[name], options.box_symmetry_rad)
    target = scene.target
    target_move = PlanarMove.identity()
    if target is not None and target.name in poses_now:
        target_move = planar_move(then[target.name], poses_now[target.name], None)

    steps = demo.steps
    g, r = segments.grasp_index, segments.release_index
    # an arm that cannot turn its gripper about the vertical (4 joints: the waist sets its heading)
    # follows the object's shift only; it grasps a part turned against its fingers a little further
    # back, by as much as the part's corners stand out further towards it (they square it up as they close)
    turns_gripper = profile.dof >= 6
    object_turn_rad = object_move.yaw_rad
    if not turns_gripper:
        object_move = PlanarMove(object_move.pivot_m, object_move.shift_m, 0.0)
        target_move = PlanarMove(target_move.pivot_m, target_move.shift_m, 0.0)
    pull_back_m = 0.0 if turns_gripper else _corner_pull_back_m(
        scene.get(segments.object_name), then[segments.object_name], poses_now[segments.object_name],
        options.box_symmetry_rad)
    t_first, t_grasp = steps[0].t_s, steps[g].t_s
    t_release = steps[r].t_s if r is not None else steps[-1].t_s
    new_steps: list[DemoStep] = []
    path = np.zeros((len(steps), 3))
    worst = 0.0
    for k, step in enumerate(steps):
        T_then = model.frame_pose(step.q_rad)
        p_then = T_then[:3, 3]
        if k <= g:                         # to the grasp: from the recorded start, onto the object
            w = segment_share(step.t_s, t_first, t_grasp, 0.0, options.blend_share)
            p_new = (1 - w) * p_then + w * object_move.apply_point(p_then)
            yaw = w * object_move.yaw_rad
        elif r is None or k <= r:          # carried: from the object's move onto the destination's
            w = segment_share(step.t_s, t_grasp, t_release, *options.transport_blend)
            p_new = (1 - w) * object_move.apply_point(p_then) + w * target_move.apply_point(p_then)
            yaw = (1 - w) * object_move.yaw_rad + w * target_move.yaw_rad
        else:                              # after the release: with the destination
            p_new = target_move.apply_point(p_then)
            yaw = target_move.yaw_rad
        if pull_back_m > 0.0:
            pulled = (w if k <= g else options.carried_pull_back_share) * pull_back_m
            radial = np.array([p_new[0], p_new[1], 0.0])
            p_new = p_new - pulled * radial / max(float(np.linalg.norm(radial)), 1e-9)
        T_new = np.eye(4)
        T_new[:3, :3] = rotation_about_z(yaw) @ T_then[:3, :3]
        T_new[:3, 3] = p_new
        # from the recorded joints, the base joint turned by the change of bearing: the nearest
        # solution, so an unmoved step keeps its recorded joints and the path stays continuous
        seed = np.asarray(step.q_rad, dtype=float).copy()
        seed[0] += float(np.arctan2(p_new[1], p_new[0]) - np.arctan2(p_then[1], p_then[0]))
        if turns_gripper:
            q, reach_error, rotation_error_rad = solve_pose_ik(model, T_new, seed)
            if rotation_error_rad > options.max_rotation_error_rad:
                raise AdaptError(f"step {k} at {step.t_s:.2f} s: the gripper cannot turn to the moved object's "
                                 f"heading ({np.degrees(rotation_error_rad):.1f}° off); nothing moved")
        else:
            q, reach_error = solve_ik(model, p_new, seed, pitch_rad=pitch_of(T_then[:3, :3]))
            q, reach_error = _refine_position(model, q, p_new, reach_error)
        if reach_error > options.max_reach_error_m:
            raise AdaptError(f"step {k} at {step.t_s:.2f} s is out of reach where the objects are now: the gripper "
                             f"would have to be at ({p_new[0]:.3f}, {p_new[1]:.3f}, {p_new[2]:.3f}) m, "
                             f"{reach_error * 1000:.0f} mm further than the arm reaches; nothing moved")
        worst = max(worst, reach_error)
        path[k] = model.frame_position(q)
        new_steps.append(DemoStep(step.t_s, q, step.gripper_closed, mode=step.mode, grasp_margin=step.grasp_margin))
    adapted = Demonstration(replace(demo.info), new_steps)
    target_name = target.name if target is not None else None
    return AdaptedDemonstration(adapted, segments, target_name, object_move, target_move, worst, path,
                                object_turn_rad)


def _corner_pull_back_m(obj: SceneObject, then: ObjectPoseReading, now: ObjectPoseReading,
                        symmetry_rad: float) -> float:
    """How much further a box's corners stand out towards a gripper that approaches along the
    horizontal line from the arm's base, now against then (0 when they stand out less)."""
    half_m = float(min(obj.half_extents_m[0], obj.half_extents_m[1]))

    def reach_m(reading: ObjectPoseReading, bearing_rad: float) -> float:
        turned = smallest_turn(reading.yaw_rad - bearing_rad, symmetry_rad)
        return half_m * (abs(np.cos(turned)) + abs(np.sin(turned)))

    bearing_then = float(np.arctan2(then.position_m[1], then.position_m[0]))
    # the approach line is the base's bearing of the part, then and now
    bearing_now = float(np.arctan2(now.position_m[1], now.position_m[0]))
    return max(reach_m(now, bearing_now) - reach_m(then, bearing_then), 0.0)


def _refine_position(model: RobotModel, q: FloatArray, target_m: FloatArray,
                     error_m: float) -> tuple[FloatArray, float]:
    """A 4-joint arm that cannot keep the recorded pitch there: position first (the pitch gives way)."""
    if error_m <= 1e-4:
        return q, error_m
    q2, error2 = solve_ik(model, target_m, q)
    return (q2, error2) if error2 < error_m else (q, error_m)


__all__ = ["AdaptError", "AdaptOptions", "AdaptedDemonstration", "NoGraspError", "PlanarMove", "Segments",
           "adapt_demonstration", "adapt_to_source", "find_segments", "planar_move", "poses_then", "scene_at",
           "smallest_turn"]


def scene_at(scene: Scene, readings: dict[str, ObjectPoseReading]) -> Scene:
    """The scene with every object that has a reading where the reading puts it (the others where
    the scene file has them): what the preflight checks an adapted path against."""
    objects = []
    for obj in scene.objects:
        reading = readings.get(obj.name)
        if reading is None:
            objects.append(obj)
            continue
        position = tuple(float(v) for v in reading.position_m)
        objects.append(replace(obj, position_m=position, yaw_rad=reading.yaw_rad))  # type: ignore[arg-type]
    return replace(scene, objects=tuple(objects))


def adapt_to_source(demo: Demonstration, profile: RobotProfile, scene: Scene, source: ObjectPoseSource,
                    max_pose_age_s: float = 1.0, options: AdaptOptions | None = None,
                    model: RobotModel | None = None, wait_s: float = 0.0) -> tuple[AdaptedDemonstration, Scene]:
    """Adapt to where a pose source sees the objects now; returns the adapted demonstration and the
    scene as it stands now. ObjectPoseError when the grasped object's or the destination's pose is
    missing or old (after waiting up to wait_s for them), AdaptError when the demonstration cannot
    be adapted."""
    model = model or RobotModel(profile)
    segments = find_segments(demo, model, scene)
    needed = [segments.object_name] + ([scene.target.name] if scene.target is not None else [])
    readings = wait_for_fresh_poses(source, needed, max_pose_age_s, wait_s)
    everything = dict(source.poses())
    everything.update(readings)
    adapted = adapt_demonstration(demo, profile, scene, readings, options, model)
    return adapted, scene_at(scene, everything)
