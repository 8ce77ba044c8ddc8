"""The simulated workspace camera: scene cameras and textures, the OpenGL renderer's geometry
against the pinhole model, ArUco markers a detector finds where they are, and the source that
draws a running simulated arm at 30 Hz in a process of its own."""

from __future__ import annotations

import math
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from handteach.devices.cameras.base import CameraError
from handteach.devices.cameras.capture import CameraCapture, decode_jpeg
from handteach.devices.cameras.sim_camera import SimCameraSource, device_state_provider, sim_camera_source
from handteach.devices.cameras.sim_render import SimSceneRenderer, pose_matrix
from handteach.devices.sim import SimDevice
from handteach.robot.kinematics import LinkKinematics
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.robot.scene_camera import SceneCameraError, camera_to_base, look_at_rotation, rpy_matrix
from handteach.robot.textures import TextureError

# A bright green disc is easy to find in the image; its centroid is its centre's projection
# to well under a tenth of a pixel at these sizes.
GREEN_BGR_MIN = np.array([0, 150, 0])
GREEN_BGR_MAX = np.array([90, 255, 90])

SPOTS_SCENE = """
name = "spots"
robots = ["px100"]

[table]
size_m = [3.0, 3.0]
center_m = [0.2, 0.0]

{spots}

[[cameras]]
name = "oblique"
position_m = [0.75, 0.45, 0.5]
look_at_m = [0.22, 0.02, 0.0]
vertical_fov_deg = 50.0
width_px = 640
height_px = 480

[[cameras]]
name = "down"
position_m = [0.3, -0.1, 0.6]
rpy_rad = [3.141592653589793, 0.0, 0.3]
vertical_fov_deg = 40.0
width_px = 320
height_px = 240

[[cameras]]
name = "on_shoulder"
link = "shoulder_link"
position_m = [0.3, 0.0, 0.3]
rpy_rad = [3.141592653589793, 0.0, 0.0]
vertical_fov_deg = 60.0
width_px = 320
height_px = 240
"""
SPOTS_M = [(0.3, 0.0), (0.25, 0.12), (0.42, -0.08), (0.18, -0.18), (0.3 * math.cos(0.4), 0.3 * math.sin(0.4))]


def _spot(i: int, x: float, y: float) -> str:
    return f"""
[[objects]]
name = "spot{i}"
role = "target"
size_m = [0.008, 0.008, 0.001]
position_m = [{x}, {y}, 0.0]
color_rgba = [0.1, 0.9, 0.1, 1.0]
"""


def write_scene(folder: Path, text: str, name: str = "test_scene.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def px100():
    return load_profile("px100")


@pytest.fixture(scope="module")
def spots_renderer(px100, tmp_path_factory):
    folder = tmp_path_factory.mktemp("spots")
    scene = load_scene(write_scene(folder, SPOTS_SCENE.format(
        spots="".join(_spot(i, x, y) for i, (x, y) in enumerate(SPOTS_M)))))
    with SimSceneRenderer(px100, scene) as renderer:
        yield renderer


def green_blobs(image: np.ndarray) -> list[tuple[float, float]]:
    """Centroids (u, v) [px] of the green blobs, OpenCV's pixel convention."""
    mask = cv2.inRange(image, GREEN_BGR_MIN, GREEN_BGR_MAX)
    count, _, stats, centroids = cv2.connectedComponentsWithStats(mask)
    return [tuple(centroids[i]) for i in range(1, count) if stats[i, cv2.CC_STAT_AREA] >= 6]


def spot_pixels(renderer: SimSceneRenderer, camera_name: str, T_camera_to_base: np.ndarray) -> np.ndarray:
    camera = renderer.scene.camera(camera_name)
    centres = np.array([renderer.object_pose(obj, None)[:3, 3] for obj in renderer.scene.objects])
    uv = camera.project(centres, T_camera_to_base)
    inside = (uv[:, 0] > 10) & (uv[:, 0] < camera.width_px - 10) & (uv[:, 1] > 10) & (uv[:, 1] < camera.height_px - 10)
    return uv[inside]


def assert_blobs_at(image: np.ndarray, expected_uv: np.ndarray, tolerance_px: float) -> float:
    height, width = image.shape[:2]
    found = np.array([(u, v) for u, v in green_blobs(image) if 10 < u < width - 10 and 10 < v < height - 10])
    assert len(found) == len(expected_uv), f"{len(found)} green spots seen, {len(expected_uv)} expected"
    worst = 0.0
    for uv in expected_uv:
        distance = float(np.min(np.linalg.norm(found - uv, axis=1)))
        worst = max(worst, distance)
    assert worst < tolerance_px, f"a spot is {worst:.2f} px from its projection K·T·p"
    return worst


# -- the camera model ------------------------------------------------------------------------------
def test_look_at_gives_the_optical_frame_x_right_y_down_z_forward() -> None:
    R = look_at_rotation([1.0, 0.0, 0.5], [0.0, 0.0, 0.5])     # looking along −x, level
    np.testing.assert_allclose(R[:, 2], [-1.0, 0.0, 0.0], atol=1e-12)   # z forward
    np.testing.assert_allclose(R[:, 0], [0.0, 1.0, 0.0], atol=1e-12)    # x right: +y seen from +x
    np.testing.assert_allclose(R[:, 1], [0.0, 0.0, -1.0], atol=1e-12)   # y down
    np.testing.assert_allclose(rpy_matrix([math.pi, 0.0, 0.0]), np.diag([1.0, -1.0, -1.0]), atol=1e-12)


def test_intrinsics_follow_the_field_of_view_and_image_centre(spots_renderer) -> None:
    camera = spots_renderer.scene.camera("oblique")
    K = camera.K()
    assert K[1, 1] == pytest.approx(240.0 / math.tan(math.radians(25.0)))
    assert K[0, 0] == K[1, 1] and (K[0, 2], K[1, 2]) == (319.5, 239.5)
    assert camera.frame_id == "oblique_optical"
    assert spots_renderer.scene.camera("").name == "oblique", "the first camera is the default"


# -- the renderer against the pinhole model ----------------------------------------------------------
@pytest.mark.parametrize("camera_name", ["oblique", "down"])
def test_rendered_spots_are_where_the_pinhole_model_projects_them(spots_renderer, px100, camera_name) -> None:
    image = spots_renderer.render(camera_name, px100.sleep_rad, 0.03)
    camera = spots_renderer.scene.camera(camera_name)
    assert image.shape == (camera.height_px, camera.width_px, 3) and image.dtype == np.uint8
    expected = spot_pixels(spots_renderer, camera_name, camera.T_camera_to_base())
    assert len(expected) >= 3
    assert_blobs_at(image, expected, tolerance_px=1.0)


def test_a_link_mounted_camera_moves_with_its_link(spots_renderer, px100) -> None:
    camera = spots_renderer.scene.camera("on_shoulder")
    kinematics = LinkKinematics(px100)
    seen = []
    for waist in (0.0, 0.4):
        q = px100.sleep_rad.copy()
        q[0] = waist
        T = camera_to_base(camera, kinematics, q, 0.03)
        np.testing.assert_allclose(T, kinematics.link_pose(q, 0.03, "shoulder_link") @ camera.T_camera_to_parent)
        # the camera is 0.3 m out along the shoulder's x, looking straight down
        np.testing.assert_allclose(T[:2, 3], [0.3 * math.cos(waist), 0.3 * math.sin(waist)], atol=1e-9)
        np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-9)
        image = spots_renderer.render(camera, q, 0.03)
        assert_blobs_at(image, spot_pixels(spots_renderer, "on_shoulder", T), tolerance_px=1.0)
        seen.append(image)
    # the spot under the camera at each waist angle is at the image centre
    for image in seen:
        centre = np.array([(camera.width_px - 1) / 2, (camera.height_px - 1) / 2])
        assert min(np.linalg.norm(np.array(green_blobs(image)) - centre, axis=1)) < 1.0
    assert not np.array_equal(seen[0], seen[1])


def test_objects_are_drawn_at_the_poses_given(spots_renderer, px100) -> None:
    moved = {"spot0": (np.array([0.34, 0.03, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))}
    image = spots_renderer.render("down", px100.sleep_rad, 0.03, moved)
    camera = spots_renderer.scene.camera("down")
    expected = camera.project(np.array([[0.34, 0.03, 0.0005]]))[0]
    assert min(np.linalg.norm(np.array(green_blobs(image)) - expected, axis=1)) < 1.0


# -- markers ------------------------------------------------------------------------------------------
MARKER_SCENE = """
name = "markers"
robots = ["px100"]

[[objects]]
name = "cube"
role = "graspable"
size_m = [0.05, 0.05, 0.05]
position_m = [0.25, 0.0, 0.025]
yaw_rad = 0.35
mass_kg = 0.05
color_rgba = [0.85, 0.2, 0.15, 1.0]

[[objects.textures]]
face = "+z"
marker = { dictionary = "DICT_4X4_50", id = 3, size_m = 0.03 }

[[objects.textures]]
face = "+x"
marker = { dictionary = "DICT_4X4_50", id = 7, size_m = 0.03 }

[[table.textures]]
center_m = [0.33, -0.1]
yaw_rad = -0.5
marker = { dictionary = "DICT_4X4_50", id = 11, size_m = 0.04 }

[[cameras]]
name = "near"
position_m = [0.55, -0.05, 0.3]
look_at_m = [0.27, -0.03, 0.0]
vertical_fov_deg = 45.0
width_px = 640
height_px = 480
"""


def marker_detector() -> cv2.aruco.ArucoDetector:
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), parameters)


def test_aruco_markers_are_detected_with_their_ids_at_their_projected_corners(px100, tmp_path) -> None:
    scene = load_scene(write_scene(tmp_path, MARKER_SCENE))
    cube = scene.get("cube")
    camera = scene.camera("near")
    with SimSceneRenderer(px100, scene) as renderer:
        image = renderer.render(camera, px100.sleep_rad, 0.03)
        T_cube = renderer.object_pose(cube, None)
    corners, ids, _ = marker_detector().detectMarkers(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    found = {int(i): c.reshape(4, 2) for i, c in zip(ids.reshape(-1), corners, strict=True)} if ids is not None else {}
    assert sorted(found) == [3, 7, 11], f"markers found: {sorted(found)}"
    expected = {
        3: (T_cube, cube.textures[0]),
        7: (T_cube, cube.textures[1]),
        11: (np.eye(4), scene.table.textures[0]),
    }
    for marker_id, (T_parent, decal) in expected.items():
        corners_parent = decal.marker_corners_in_parent()
        corners_base = corners_parent @ T_parent[:3, :3].T + T_parent[:3, 3]
        projected = camera.project(corners_base)
        error = np.linalg.norm(found[marker_id] - projected, axis=1)
        assert error.max() < 1.0, f"marker {marker_id}: corners {error.round(2)} px from their projections"
    # the side marker's frame: z out of the +x face, image up along the cube's +z
    side = cube.textures[1].T_decal_to_parent
    np.testing.assert_allclose(side[:3, 2], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(side[:3, 1], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(side[:3, 3], [0.025, 0.0, 0.0])


def test_a_marker_follows_its_cube_and_its_pose_estimate_is_the_cubes(px100, tmp_path) -> None:
    scene = load_scene(write_scene(tmp_path, MARKER_SCENE))
    camera = scene.camera("near")
    yaw = 1.1
    pose = (np.array([0.27, -0.02, 0.025]), np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]))
    with SimSceneRenderer(px100, scene) as renderer:
        image = renderer.render(camera, px100.sleep_rad, 0.03, {"cube": pose})
    corners, ids, _ = marker_detector().detectMarkers(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    top = corners[list(ids.reshape(-1)).index(3)].reshape(4, 2)
    decal = scene.get("cube").textures[0]
    ok, rvec, tvec = cv2.solvePnP(decal.marker_corners_m(), top.astype(np.float64), camera.K(), None,
                                  flags=cv2.SOLVEPNP_IPPE_SQUARE)
    assert ok
    T_marker_to_camera = np.eye(4)
    T_marker_to_camera[:3, :3] = cv2.Rodrigues(rvec)[0]
    T_marker_to_camera[:3, 3] = tvec.reshape(3)
    T_marker_to_base = camera.T_camera_to_base() @ T_marker_to_camera
    truth = pose_matrix(*pose) @ decal.T_decal_to_parent
    corners_base = decal.marker_corners_m() @ truth[:3, :3].T + truth[:3, 3]
    corner_error_px = np.linalg.norm(top - camera.project(corners_base), axis=1)
    assert corner_error_px.max() < 1.0, f"corners {corner_error_px.round(2)} px from their projections"
    # a 3 cm marker 0.3 m away: a tenth of a pixel on its corners is a millimetre or two in depth
    error_m = np.linalg.norm(T_marker_to_base[:3, 3] - truth[:3, 3])
    assert error_m < 0.005, f"marker position {1000 * error_m:.1f} mm off (corners {corner_error_px.round(2)} px)"
    angle = math.acos(np.clip((np.trace(T_marker_to_base[:3, :3].T @ truth[:3, :3]) - 1) / 2, -1, 1))
    assert math.degrees(angle) < 3.0, f"marker orientation {math.degrees(angle):.1f}° off"


# -- scene errors --------------------------------------------------------------------------------------
CAMERA = """
[[cameras]]
name = "workspace"
position_m = [0.6, 0.3, 0.4]
look_at_m = [0.1, 0.0, 0.0]
"""


@pytest.mark.parametrize(("text", "words"), [
    (CAMERA.replace('look_at_m', 'fov_deg = 40\nlook_at_m'), ["bad.toml", "'workspace'", "unknown field fov_deg"]),
    (CAMERA + 'rpy_rad = [0, 0, 0]\n', ["bad.toml", "'workspace'", "exactly one of look_at_m and rpy_rad"]),
    (CAMERA.replace("[0.6, 0.3, 0.4]", "[0.6, 0.3]"), ["bad.toml", "position_m needs 3 finite numbers"]),
    (CAMERA + "width_px = 10.5\n", ["bad.toml", "width_px"]),
    (CAMERA + "vertical_fov_deg = 180\n", ["bad.toml", "vertical_fov_deg"]),
    (CAMERA.replace('"workspace"', '"Work Space"'), ["bad.toml", "name must be lowercase"]),
    (CAMERA + CAMERA, ["bad.toml", "two cameras are named 'workspace'"]),
    (CAMERA.replace("[0.1, 0.0, 0.0]", "[0.6, 0.3, 0.0]"), ["bad.toml", "look_at_m", "up direction"]),
])
def test_bad_cameras_are_refused_naming_the_file_and_field(tmp_path, text, words) -> None:
    with pytest.raises(SceneCameraError) as error:
        load_scene(write_scene(tmp_path, 'name = "bad"\n' + text, "bad.toml"))
    for word in words:
        assert word in str(error.value)


CUBE = """
[[objects]]
name = "cube"
role = "graspable"
size_m = [0.04, 0.04, 0.04]
position_m = [0.2, 0.0, 0.02]
"""


@pytest.mark.parametrize(("texture", "words"), [
    ('face = "top"\nmarker = { id = 1, size_m = 0.02 }', ["bad.toml", "'cube'", "face must be one of"]),
    ('face = "+z"\nmarker = { id = 50, size_m = 0.02 }', ["'cube'", "marker.id", "0 to 49"]),
    ('face = "+z"\nmarker = { dictionary = "DICT_9X9_5", id = 1, size_m = 0.02 }', ["marker.dictionary"]),
    ('face = "+z"\nmarker = { id = 1, size_m = 0.04 }', ["'cube'", "does not fit on face +z"]),
    ('face = "+z"\nimage = "missing.png"', ["'cube'", "image 'missing.png' not found"]),
    ('face = "+z"\nimage = "a.png"\nmarker = { id = 1, size_m = 0.02 }', ["exactly one of image and marker"]),
    ('face = "+z"\nmarker = { id = 1, size_m = 0.02, side = 2 }', ["marker has unknown field side"]),
    ('face = "+z"\ncolour = 1\nmarker = { id = 1, size_m = 0.02 }', ["unknown field colour"]),
])
def test_bad_textures_are_refused_naming_the_file_object_and_field(tmp_path, texture, words) -> None:
    with pytest.raises(TextureError) as error:
        load_scene(write_scene(tmp_path, f'name = "bad"\n{CUBE}\n[[objects.textures]]\n{texture}\n', "bad.toml"))
    for word in words:
        assert word in str(error.value)


def test_an_image_texture_is_drawn_where_the_scene_puts_it(px100, tmp_path) -> None:
    picture = np.zeros((40, 80, 3), dtype=np.uint8)
    picture[:, :] = (30, 200, 30)              # BGR green, as the spot finder looks for
    cv2.imwrite(str(tmp_path / "sticker.png"), picture)
    text = f"""name = "sticker"
[[table.textures]]
center_m = [0.3, 0.05]
image = "sticker.png"
size_m = [0.02, 0.01]
{CAMERA}"""
    scene = load_scene(write_scene(tmp_path, text))
    with SimSceneRenderer(px100, scene) as renderer:
        image = renderer.render("workspace", px100.sleep_rad, 0.03)
    blobs = green_blobs(image)
    expected = scene.camera().project(np.array([[0.3, 0.05, 0.0]]))[0]
    assert len(blobs) == 1 and np.linalg.norm(np.array(blobs[0]) - expected) < 1.0


def test_unknown_cameras_and_links_are_refused_by_name(px100, tmp_path) -> None:
    scene = load_scene(write_scene(tmp_path, 'name = "x"\n' + CAMERA + CAMERA.replace(
        '"workspace"', '"wrist"') + 'link = "panda_hand"\n', "links.toml"))

    def provider():
        return px100.home_rad, 0.05, {}

    with pytest.raises(CameraError, match=r"links.toml has no camera 'nope' \(cameras: workspace, wrist\)"):
        SimCameraSource(px100, scene, "nope", provider)
    with pytest.raises(CameraError, match=r"links.toml: camera 'wrist': link 'panda_hand' is not a link of px100"):
        SimCameraSource(px100, scene, "wrist", provider)
    with pytest.raises(SceneCameraError, match="panda_hand"):
        SimSceneRenderer(px100, scene)
    with pytest.raises(KeyError, match="places no camera"):
        load_scene("table").camera()


def test_the_default_scenes_have_a_workspace_camera_that_sees_the_cube() -> None:
    for robot in ("px100", "panda"):
        profile = load_profile(robot)
        scene = load_scene(profile.default_scene)
        camera = scene.camera("workspace")
        assert (camera.width_px, camera.height_px) == (640, 480) and not camera.link
        cube = np.array(scene.get("cube").position_m)
        distance = float(np.linalg.norm(camera.T_camera_to_base()[:3, 3] - cube))
        assert 0.6 < distance < 1.0, f"{robot}: the camera is {distance:.2f} m from the cube"
        u, v = camera.project(cube[None])[0]
        assert 0 < u < 640 and 0 < v < 480


# -- the source -----------------------------------------------------------------------------------------
def test_the_source_delivers_30_hz_from_a_running_sim_device(px100) -> None:
    device = SimDevice(px100, realtime=True)
    device.connect()
    try:
        source = sim_camera_source(device, camera_name="workspace")
        assert source.frame_id == "workspace_optical" and source.label == "sim:workspace"
        capture = CameraCapture(source, "workspace")
        capture.start()
        try:
            deadline = time.monotonic() + 30.0
            while capture.stats.captured < 3 and time.monotonic() < deadline:
                time.sleep(0.05)
            first = capture.latest
            n0, t0 = capture.stats.captured, time.monotonic()
            device.move_to(px100.home_rad, 1.5, blocking=False)
            time.sleep(2.0)
            n1, t1 = capture.stats.captured, time.monotonic()
            last = capture.latest
        finally:
            capture.stop()
        rate_hz = (n1 - n0) / (t1 - t0)
        # 30 Hz on an idle machine; the renderer's process yields the cores, so a busy one costs it frames
        assert 20.0 <= rate_hz <= 31.0, f"{rate_hz:.1f} frames/s"
        assert capture.stats.error is None and not capture.stats.gaps
        assert first is not None and last is not None and last.capture_time_s > first.capture_time_s
        assert last.capture_time_s <= time.monotonic()
        assert (last.width_px, last.height_px, last.frame_id) == (640, 480, "workspace_optical")
        before, after = decode_jpeg(first.jpeg), decode_jpeg(last.jpeg)
        assert np.abs(before.astype(int) - after.astype(int)).max() > 100, "the arm moved in the images"
        assert not source._process, "closed: the renderer's process is gone"
    finally:
        device.disconnect()


def test_raw_frames_through_shared_memory_match_the_renderer(px100) -> None:
    scene = load_scene("seed_b")
    q = px100.home_rad + np.array([0.3, 0.2, -0.2, 0.1])

    def provider():
        return q, 0.05, {}

    source = SimCameraSource(px100, scene, "", provider, transport="shm")
    source.open()
    try:
        image = None
        for _ in range(100):
            frame = source.read(1.0)
            if frame is not None:
                image = frame.image_bgr
                break
    finally:
        source.close()
    with SimSceneRenderer(px100, scene) as renderer:
        expected = renderer.render("workspace", q, 0.05)
    assert image is not None and np.array_equal(image, expected)
    np.testing.assert_allclose(source.T_camera_to_base(), scene.camera().T_camera_to_base())


def test_the_state_provider_reads_a_sim_process_device(px100) -> None:
    from handteach.devices.sim_process import SimProcessDevice

    device = SimProcessDevice(px100)
    device.connect()
    try:
        q, width, poses = device_state_provider(device)()
    finally:
        device.disconnect()
    assert q.shape == (4,) and 0.0 < width < 0.1
    position, quaternion = poses["cube"]
    np.testing.assert_allclose(position, load_scene("seed_b").get("cube").position_m, atol=0.01)
    assert len(quaternion) == 4
    with pytest.raises(CameraError, match="not connected"):
        device_state_provider(device)()


def test_a_real_arm_has_no_sim_camera(px100) -> None:
    from handteach.devices.null import NullDevice

    with pytest.raises(CameraError, match="needs a simulated arm"):
        sim_camera_source(NullDevice(px100), load_scene("seed_b"))


def test_the_bench_section_is_registered_and_prints_its_figures() -> None:
    from handteach.bench import sim_camera
    from handteach.commands.bench import SECTIONS

    assert SECTIONS["sim_camera"] == "handteach.bench.sim_camera"
    figures = {"triangles": 180, "render_fps": 120.0, "render_frame_ms": 8.1, "camera_fps": 30.0,
               "child_frame_ms": 12.0, "realtime_factor_off": 1.0, "realtime_factor_on": 0.999,
               "physics_lag_p99_ms_off": 1.2, "physics_lag_p99_ms_on": 1.9, "fast_steps_per_s_off": 5000,
               "fast_steps_per_s_on": 4500, "fast_slowdown": 0.1, "fast_camera_fps": 12.0,
               "parent_cpu_ms_jpeg": 0.6, "parent_cpu_ms_shm": 1.6}
    text = sim_camera.table({"raster_threads": "1", "load_average_after": [1.0], "px100": figures})
    assert "px100" in text and "5000→4500 (-10%)" in text and "0.6|1.6" in text
