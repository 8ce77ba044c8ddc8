"""Objects located by their markers in the simulated workspace camera, through the whole chain:
the camera calibrated from board views (intrinsics, then extrinsics from the board on the
table), then the cube found at random placements, against the simulator's poses; a marker not
seen, cut by the image's edge or appearing twice gives no pose, never a wrong one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handteach.devices.cameras.sim_calibration import calibrate_in_sim
from handteach.devices.cameras.sim_render import SimSceneRenderer
from handteach.robot.object_pose import fresh_poses
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.vision.markers import MarkerError, MarkerObjectPoses, scene_object_markers

# where the cube goes: on the table around each arm's pick-and-place (clear of the platform
# and the arm's base), or back on its platform; the px100's camera is 0.6–0.85 m from them,
# the Panda's 1.0–1.25 m (its markers are 11–14 px there: see the limits below)
REGIONS = {"px100": ((0.10, -0.25), (0.30, 0.25)), "panda": ((0.35, -0.25), (0.65, 0.30))}
ARMS = [("px100", "seed_b"), ("panda", "seed_b_panda")]
# position p50 / max [mm], yaw max [deg] over the sightings
LIMITS = {"px100": (3.0, 8.0, 2.0), "panda": (6.0, 15.0, 2.0)}


@pytest.fixture(scope="module", params=ARMS, ids=[a for a, _ in ARMS])
def calibrated(request):
    robot, scene_name = request.param
    profile, scene = load_profile(robot), load_scene(scene_name)
    with SimSceneRenderer(profile, scene) as renderer:
        camera = scene.camera("workspace")
        result = calibrate_in_sim(renderer, camera, np.random.default_rng(21))
        yield renderer, camera, result


def quaternion_yaw(yaw: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]


def source_for(calibrated, **kwargs) -> MarkerObjectPoses:
    renderer, camera, result = calibrated
    return MarkerObjectPoses.for_scene(renderer.scene, result.intrinsics.K, result.intrinsics.dist,
                                       result.extrinsics.T_camera_to_base, **kwargs)


def render(renderer, camera, position, yaw):
    profile = renderer.profile
    return renderer.render(camera, profile.home_rad, profile.gripper.open_width_m,
                           {"cube": (tuple(position), quaternion_yaw(yaw))})


def test_the_scenes_markers_are_the_cubes_and_one_id_on_two_objects_is_refused(tmp_path) -> None:
    for _, scene_name in ARMS:
        markers = scene_object_markers(load_scene(scene_name))
        assert sorted(m.marker_id for m in markers) == [0, 1, 2, 3, 4]
        assert {m.object_name for m in markers} == {"cube"}
    text = """
name = "twins"
[[objects]]
name = "a"
role = "graspable"
size_m = [0.04, 0.04, 0.04]
position_m = [0.2, 0.0, 0.02]
[[objects.textures]]
face = "+z"
marker = { dictionary = "DICT_4X4_50", id = 5, size_m = 0.03 }
[[objects]]
name = "b"
role = "graspable"
size_m = [0.04, 0.04, 0.04]
position_m = [0.2, 0.1, 0.02]
[[objects.textures]]
face = "+z"
marker = { dictionary = "DICT_4X4_50", id = 5, size_m = 0.03 }
"""
    path = tmp_path / "twins.toml"
    path.write_text(text)
    with pytest.raises(MarkerError, match="'a' and 'b' both carry marker 5"):
        scene_object_markers(load_scene(path))


def test_random_placements_are_found_where_the_simulator_put_them(calibrated) -> None:
    renderer, camera, _ = calibrated
    robot = renderer.profile.name
    source = source_for(calibrated, smoothing=1.0)
    rng = np.random.default_rng(4)
    platform_top = renderer.scene.get("cube").position_m
    position_errors, yaw_errors, missing = [], [], 0
    for i in range(24):
        yaw = rng.uniform(-math.pi, math.pi)
        if i % 4 == 0:
            position = np.array(platform_top)
        else:
            position = np.array([*rng.uniform(*REGIONS[robot]), 0.02])
        source.feed(render(renderer, camera, position, yaw), stamp_s=float(i))
        reading = source.poses().get("cube")
        if reading is None:
            missing += 1
            continue
        assert reading.stamp_s == float(i) and 0.0 < reading.quality <= 1.0
        position_errors.append(1000.0 * float(np.linalg.norm(reading.position_m - position)))
        yaw_errors.append(math.degrees(abs((reading.yaw_rad - yaw + math.pi) % (2 * math.pi) - math.pi)))
    p50_limit, max_limit, yaw_limit = LIMITS[robot]
    assert len(position_errors) >= 6, f"{robot}: the cube was found {len(position_errors)} times of 24"
    p50, worst = float(np.median(position_errors)), max(position_errors)
    assert p50 <= p50_limit and worst <= max_limit, \
        f"{robot}: position error p50 {p50:.1f} mm, max {worst:.1f} mm ({len(position_errors)} found, {missing} not)"
    assert max(yaw_errors) <= yaw_limit, f"{robot}: yaw error up to {max(yaw_errors):.2f}°"


def test_an_object_not_seen_has_no_pose_and_the_replay_is_refused_it(calibrated) -> None:
    renderer, camera, _ = calibrated
    source = source_for(calibrated, clock=lambda: 10.0)
    cube = np.array(renderer.scene.get("cube").position_m)
    source.feed(render(renderer, camera, cube, 1.5), stamp_s=9.9)
    assert "cube" in fresh_poses(source, ["cube"], max_age_s=0.5)
    # the cube leaves the camera's view (behind it): the next frame gives it no pose at all
    source.feed(render(renderer, camera, camera.T_camera_to_base()[:3, 3] + (0.0, 0.0, 0.5), 0.3), stamp_s=10.0)
    assert "cube" not in source.poses()
    from handteach.robot.object_pose import ObjectPoseError

    with pytest.raises(ObjectPoseError, match="no pose for 'cube'"):
        fresh_poses(source, ["cube"], max_age_s=0.5)


def test_the_filter_settles_a_still_object_and_restarts_when_it_moves(calibrated) -> None:
    renderer, camera, _ = calibrated
    source = source_for(calibrated, smoothing=0.3)
    cube = np.array(renderer.scene.get("cube").position_m)
    image = render(renderer, camera, cube, 1.5)
    for k in range(5):
        source.feed(image, stamp_s=float(k))
    settled = source.poses()["cube"]
    assert np.linalg.norm(settled.position_m - cube) < 0.008
    moved = np.array([cube[0] - 0.05, cube[1] - 0.3, 0.02])
    source.feed(render(renderer, camera, moved, 1.5), stamp_s=5.0)
    reading = source.poses().get("cube")
    if reading is not None:       # it jumped: the newest sighting alone, not an average with the old place
        assert np.linalg.norm(reading.position_m - moved) < 0.015


def test_a_marker_cut_by_the_image_edge_gives_no_wrong_pose(calibrated) -> None:
    renderer, camera, _ = calibrated
    source = source_for(calibrated)
    # slide the cube along the table until its top marker's centre is on the image's left edge
    T = camera.T_camera_to_base()
    start = np.array(renderer.scene.get("cube").position_m)
    direction = -T[:3, 0] * (1.0, 1.0, 0.0)
    direction /= np.linalg.norm(direction)            # the image's −x on the table, roughly
    placed = None
    for step in np.linspace(0.0, 1.5, 600):
        position = start + step * direction
        top = position + (0.0, 0.0, 0.02)
        u = camera.project(top[None])[0][0]
        if u <= 0.0:
            placed = position
            break
    assert placed is not None
    report = source.feed(render(renderer, camera, placed, 0.0), stamp_s=1.0)
    reading = source.poses().get("cube")
    if reading is not None:       # other markers of the cube may still be whole in view: then it must be right
        assert np.linalg.norm(reading.position_m - placed) < 0.012, report
    else:
        assert "cube" not in report.seen


def test_two_markers_with_one_id_in_view_give_no_pose_and_are_reported(tmp_path) -> None:
    profile = load_profile("px100")
    base = load_scene("seed_b")
    text = base.source_path.read_text() + """
[[table.textures]]
# a stray print of the cube's top marker on the table
center_m = [0.25, -0.1]
marker = { dictionary = "DICT_4X4_50", id = 0, size_m = 0.03 }
"""
    path = tmp_path / "stray.toml"
    path.write_text(text)
    scene = load_scene(path)
    camera = scene.camera("workspace")
    with SimSceneRenderer(profile, scene) as renderer:
        image = renderer.render(camera, profile.home_rad, profile.gripper.open_width_m)
    source = MarkerObjectPoses([m for m in scene_object_markers(scene) if m.marker_id == 0], camera.K(), None,
                               camera.T_camera_to_base())
    report = source.feed(image, stamp_s=0.0)
    assert "cube" not in source.poses()
    assert any("2 markers with id 0" in problem for problem in report.problems), report.problems
