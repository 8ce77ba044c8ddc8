"""The adapted replay in the physics simulator: a demonstration moved with the cube and the
destination to where they are now places the cube; replayed as recorded it does not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.devices.sim_object_poses import SimObjectPoses
from handteach.robot.kinematics import RobotModel
from handteach.robot.object_pose import FixedObjectPoses, ObjectPoseError, ObjectPoseReading
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.runs.validation import (
    Placement,
    place_scene,
    record_cartesian_demonstration,
    record_demonstration,
)
from handteach.teach.adapt import AdaptError, adapt_demonstration, adapt_to_source, find_segments
from handteach.teach.playback import PlaybackOptions, Player
from handteach.teach.store import read_demonstration

SCENES = {"px100": "seed_b", "panda": "seed_b_panda"}


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """One demonstration per arm, taught by the demo hand: the PX100 through the joint mapping (no
    grasp modes, only gripper events), the Panda through the Cartesian mapping and its modes."""
    demos: dict[str, object] = {}
    for robot, scene_name in SCENES.items():
        profile, scene = load_profile(robot), load_scene(scene_name)
        folder = tmp_path_factory.mktemp(robot)
        if robot == "px100":
            path, _ = record_demonstration(profile, scene, folder)
        else:
            path, _, _ = record_cartesian_demonstration(profile, scene, folder)
        demos[robot] = read_demonstration(Path(path))
    return demos


def _replay(robot: str, demo, placement: Placement, adapt: bool) -> tuple[bool, float, str | None]:
    """(placed within tolerance, placement error [m], why the replay failed)."""
    profile, scene = load_profile(robot), load_scene(SCENES[robot])
    with SimDevice(profile, scene=scene) as arm:
        target_m = place_scene(arm, scene, placement)
        to_play, scene_now = demo, scene
        if adapt:
            adapted, scene_now = adapt_to_source(demo, profile, scene, SimObjectPoses(arm))
            to_play = adapted.demo
        result = Player(arm, PlaybackOptions(restore_objects=False), scene=scene_now).play(to_play)
        arm.advance(0.5)
        cube_m = arm.object_pose("cube")[0]
    error_m = float(np.linalg.norm(cube_m[:2] - target_m[:2]))
    on_table = cube_m[2] < 0.5 * scene.get("cube").size_m[2] + 0.005
    return result.ok and on_table and error_m <= scene.target_tolerance_m, error_m, result.failed


@pytest.mark.parametrize("robot,seed", [("px100", 3), ("px100", 8), ("panda", 3), ("panda", 8)])
def test_the_adapted_replay_places_a_moved_cube_on_a_moved_destination(taught, robot: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    # large moves: 4–6 cm for the cube (its platform with it) and the destination, a 20–45° turn
    angle, distance = rng.uniform(0, 2 * np.pi), rng.uniform(0.04, 0.06)
    target_angle, target_distance = rng.uniform(0, 2 * np.pi), rng.uniform(0.04, 0.06)
    placement = Placement((distance * np.cos(angle), distance * np.sin(angle)),
                          float(np.radians(rng.choice([-1, 1]) * rng.uniform(20, 45))),
                          (target_distance * np.cos(target_angle), target_distance * np.sin(target_angle)))
    demo = taught[robot]
    placed, error_m, failed = _replay(robot, demo, placement, adapt=True)
    assert placed, f"adapted: {error_m * 1000:.1f} mm from the destination ({failed})"
    plain_placed, plain_error_m, _ = _replay(robot, demo, placement, adapt=False)
    assert not plain_placed, f"replayed as recorded it should miss the moved parts ({plain_error_m * 1000:.1f} mm)"


def test_a_joint_mapping_recording_adapts_through_its_gripper_events(taught) -> None:
    demo = taught["px100"]
    assert all(step.mode is None for step in demo.steps), "the joint mapping records no grasp modes"
    profile, scene = load_profile("px100"), load_scene("seed_b")
    segments = find_segments(demo, RobotModel(profile), scene)
    assert demo.steps[segments.grasp_index].gripper_closed and not demo.steps[segments.grasp_index - 1].gripper_closed
    assert segments.release_index is not None and not demo.steps[segments.release_index].gripper_closed
    assert segments.object_name == "cube"


def test_an_unmoved_scene_keeps_the_recorded_joints(taught) -> None:
    for robot, scene_name in SCENES.items():
        profile, scene = load_profile(robot), load_scene(scene_name)
        demo = taught[robot]
        poses = {obj.name: (np.asarray(obj.position_m), np.array([0.0, 0.0, np.sin(obj.yaw_rad / 2),
                                                                  np.cos(obj.yaw_rad / 2)]))
                 for obj in scene.objects}
        readings = FixedObjectPoses(poses).poses()
        segments = find_segments(demo, RobotModel(profile), scene)
        recorded = demo.steps[segments.grasp_index].objects.get("cube")
        if recorded is not None:   # the window's recordings hold the cube's pose at the grasp
            readings["cube"] = ObjectPoseReading(recorded.position_m, recorded.quaternion_xyzw, 0.0)
        adapted = adapt_demonstration(demo, profile, scene, readings)
        worst = max(float(np.max(np.abs(a.q_rad - b.q_rad))) for a, b in zip(adapted.demo.steps, demo.steps,
                                                                               strict=True))
        assert worst < 1e-3, (robot, worst)


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_a_cube_out_of_reach_is_refused_by_name_before_any_motion(taught, robot: str) -> None:
    profile, scene = load_profile(robot), load_scene(SCENES[robot])
    cube = scene.get("cube")
    far = np.asarray(cube.position_m) * np.array([3.0, 3.0, 1.0])     # three times as far from the base
    target = scene.target
    poses = FixedObjectPoses({"cube": (far, np.array([0.0, 0.0, 0.0, 1.0])),
                              target.name: (np.asarray(target.position_m), np.array([0.0, 0.0, 0.0, 1.0]))})
    with SimDevice(profile, scene=scene) as arm:
        before = arm.state().q_rad.copy()
        with pytest.raises(AdaptError, match=r"step \d+ at [\d.]+ s is out of reach .* mm further than the arm"):
            adapt_to_source(taught[robot], profile, scene, poses)
        assert np.max(np.abs(arm.state().q_rad - before)) < 1e-9


def test_a_missing_or_stale_pose_is_refused(taught) -> None:
    profile, scene = load_profile("px100"), load_scene("seed_b")
    clock = [100.0]
    stale = FixedObjectPoses({"cube": (np.asarray(scene.get("cube").position_m), np.array([0, 0, 0, 1.0]))},
                             clock=lambda: clock[0])
    clock[0] += 2.0
    with pytest.raises(ObjectPoseError, match="no pose for 'cube' for 2.0 s"):
        adapt_to_source(taught["px100"], profile, scene, stale, max_pose_age_s=1.0)
    nothing = FixedObjectPoses({})
    with pytest.raises(ObjectPoseError, match="no pose for 'cube'"):
        adapt_to_source(taught["px100"], profile, scene, nothing)
