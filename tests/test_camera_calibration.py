"""Workspace-camera calibration: the ChArUco board and its print, intrinsics from held boards,
extrinsics from the board on the table or a marker on the gripper, all on the simulated
camera against the scene camera's K and pose; poor sets refused with what to do; the saved
profile round-trips and a damaged one is refused by name."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from handteach.devices.cameras.sim_calibration import (
    INTRINSICS_BOARD,
    TABLE_BOARDS,
    SimBoardCamera,
    axis_angle,
    board_on_table,
    calibrate_in_sim,
    hand_eye_in_sim,
    held_board_poses,
)
from handteach.devices.cameras.sim_render import SimSceneRenderer
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.vision.camera_profile import (
    CameraProfile,
    CameraProfileError,
    camera_profile_path,
    load_camera_profile,
    save_camera_profile,
)
from handteach.vision.charuco import (
    BoardDetector,
    BoardError,
    BoardSpec,
    board_pdf_bytes,
    parse_board_spec,
    pdf_page_size_m,
    png_dpi,
    write_board_png,
)
from handteach.vision.extrinsics import ExtrinsicsError, extrinsics_from_board, extrinsics_hand_eye
from handteach.vision.intrinsics import (
    Intrinsics,
    IntrinsicsError,
    ViewCollection,
    calibrate_intrinsics,
    rotation_angle_deg,
)

ARMS = [("px100", "seed_b"), ("panda", "seed_b_panda")]


@pytest.fixture(scope="module", params=ARMS, ids=[a for a, _ in ARMS])
def arm(request):
    robot, scene_name = request.param
    profile, scene = load_profile(robot), load_scene(scene_name)
    with SimSceneRenderer(profile, scene) as renderer:
        yield renderer, scene.camera("workspace")


def pose_error(T: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    return 1000.0 * float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])), rotation_angle_deg(T[:3, :3].T @ T_true[:3, :3])


# -- the board ---------------------------------------------------------------------------------------
def test_board_specs_parse_and_bad_ones_say_what_is_accepted() -> None:
    spec = parse_board_spec("7x5:33:25:DICT_5X5_100")
    assert (spec.squares_x, spec.squares_y, spec.square_m, spec.marker_m) == (7, 5, 0.033, 0.025)
    assert parse_board_spec(spec.text) == spec
    for text, words in [("7x5:35", "COLSxROWS:SQUARE_MM:MARKER_MM"), ("7x5:35:40", "smaller than the square"),
                        ("7x5:35:26:DICT_9X9_1", "not an OpenCV ArUco dictionary"),
                        ("20x20:35:26:DICT_4X4_50", "needs 200 markers")]:
        with pytest.raises(BoardError, match=words):
            parse_board_spec(text)


def test_the_printed_board_has_its_exact_size(tmp_path) -> None:
    spec = BoardSpec()
    width_m, height_m = spec.image_extent_m()
    image = spec.image()
    assert image.shape == (round(height_m / spec.square_m * 120), round(width_m / spec.square_m * 120))
    png = write_board_png(spec, tmp_path / "board.png")
    dpi_x, _ = png_dpi(png)
    assert image.shape[1] / dpi_x * 0.0254 == pytest.approx(width_m, rel=1e-3)
    pdf = board_pdf_bytes(spec, "a4")
    assert pdf.startswith(b"%PDF-1.4") and pdf.rstrip().endswith(b"%%EOF")
    assert pdf_page_size_m(pdf) == pytest.approx((0.297, 0.210))      # landscape A4
    # the picture is placed w x h points: its exact size on paper
    head = pdf.split(b"cm /Board Do")[0].split(b"q ")[-1].split()
    assert float(head[0]) / (72 / 0.0254) == pytest.approx(width_m, abs=1e-6)
    assert float(head[3]) / (72 / 0.0254) == pytest.approx(height_m, abs=1e-6)
    with pytest.raises(BoardError, match="does not fit"):
        board_pdf_bytes(parse_board_spec("9x7:40:30"), "a4")


def test_a_rendered_board_is_found_where_the_pinhole_model_puts_its_corners(arm) -> None:
    renderer, camera = arm
    spec = parse_board_spec(INTRINSICS_BOARD)
    pose = held_board_poses(camera, spec, 1, np.random.default_rng(3), max_tilt_deg=30.0)[0]
    view = BoardDetector(spec).detect(SimBoardCamera(renderer, spec).image(camera, pose.T_sheet_to_base))
    assert view.count >= 20
    T_board = pose.T_sheet_to_base @ spec.T_board_to_sheet()
    corners = spec.corners_m()[view.corner_ids] @ T_board[:3, :3].T + T_board[:3, 3]
    error = np.linalg.norm(camera.project(corners) - view.corners_px, axis=1)
    assert error.max() < 0.4, f"board corners {error.max():.2f} px from their projections"


# -- the whole chain against the simulator ------------------------------------------------------------
def test_intrinsics_and_extrinsics_match_the_simulated_camera(arm) -> None:
    renderer, camera = arm
    result = calibrate_in_sim(renderer, camera, np.random.default_rng(11))
    K, K_true = result.intrinsics.K, camera.K()
    assert abs(result.intrinsics.fx / K_true[0, 0] - 1) < 0.01 and abs(result.intrinsics.fy / K_true[1, 1] - 1) < 0.01
    assert np.abs(K[:2, 2] - K_true[:2, 2]).max() < 3.0, f"principal point {K[:2, 2]} against {K_true[:2, 2]}"
    assert result.intrinsics.rms_px < 0.3 and len(result.intrinsics.per_view_rms_px) == result.views_kept
    mm, deg = pose_error(result.extrinsics.T_camera_to_base, camera.T_camera_to_base())
    assert mm < 5.0 and deg < 0.5, f"camera pose {mm:.1f} mm, {deg:.2f}° off"
    assert result.extrinsics.method == "board" and max(result.extrinsics.residual_mm) < 1.0


def _collect(renderer, camera, poses):
    spec = parse_board_spec(INTRINSICS_BOARD)
    collection = ViewCollection(spec, (camera.width_px, camera.height_px))
    detector, board = BoardDetector(spec), SimBoardCamera(renderer, spec)
    verdicts = [collection.offer(detector.detect(image)) for image in board.images(camera, poses)]
    return collection, verdicts


def test_a_board_held_flat_to_the_camera_is_refused(arm) -> None:
    renderer, camera = arm
    spec = parse_board_spec(INTRINSICS_BOARD)
    poses = held_board_poses(camera, spec, 14, np.random.default_rng(5), max_tilt_deg=6.0)
    collection, _ = _collect(renderer, camera, poses)
    assert "tilted" in collection.feedback()
    with pytest.raises(IntrinsicsError, match="flat to the camera"):
        calibrate_intrinsics(collection)


def test_tilts_about_one_axis_only_are_refused(arm) -> None:
    renderer, camera = arm
    spec = parse_board_spec(INTRINSICS_BOARD)
    poses = held_board_poses(camera, spec, 14, np.random.default_rng(6), min_tilt_deg=25.0, tilt_axis_deg=0.0)
    collection, _ = _collect(renderer, camera, poses)
    with pytest.raises(IntrinsicsError, match="about two axes"):
        calibrate_intrinsics(collection)


def test_too_few_views_and_repeated_views_are_refused(arm) -> None:
    renderer, camera = arm
    spec = parse_board_spec(INTRINSICS_BOARD)
    poses = held_board_poses(camera, spec, 5, np.random.default_rng(7))
    collection, verdicts = _collect(renderer, camera, poses + poses[:1])
    assert [v.kept for v in verdicts] == [True] * 5 + [False]
    assert "same pose as view 1" in verdicts[-1].reason
    assert "more views" in collection.feedback()
    with pytest.raises(IntrinsicsError, match="5 views"):
        calibrate_intrinsics(collection)


def test_a_view_without_the_board_is_turned_away(arm) -> None:
    renderer, camera = arm
    spec = parse_board_spec(INTRINSICS_BOARD)
    collection = ViewCollection(spec, (camera.width_px, camera.height_px))
    verdict = collection.offer(BoardDetector(spec).detect(SimBoardCamera(renderer, spec).image(camera, None)))
    assert not verdict.kept and "board corners seen" in verdict.reason


def test_extrinsics_from_a_covered_board_or_a_wrong_pose_are_refused(arm) -> None:
    renderer, camera = arm
    layout = TABLE_BOARDS[renderer.profile.name]
    spec = parse_board_spec(layout.board)
    intrinsics = Intrinsics(camera.width_px, camera.height_px, camera.K(), np.zeros(5))
    board_camera, detector = SimBoardCamera(renderer, spec), BoardDetector(spec)
    views = []
    for center, yaw in layout.placements:
        T_sheet, T_board = board_on_table(spec, center, yaw)
        views.append((detector.detect(board_camera.image(camera, T_sheet)), T_board))
    ok = extrinsics_from_board(intrinsics, spec, views)
    assert pose_error(ok.T_camera_to_base, camera.T_camera_to_base())[0] < 5.0
    assert len(ok.residual_deg) == 2 and max(ok.residual_deg) < 0.5
    # the operator says the second placement lies 3 cm from where it does: the two views disagree
    view, T_board = views[1]
    T_wrong = T_board.copy()
    T_wrong[:3, 3] += (0.03, 0.0, 0.0)
    with pytest.raises(ExtrinsicsError, match="check the board's pose"):
        extrinsics_from_board(intrinsics, spec, [views[0], (view, T_wrong)])
    covered = type(view)(view.corner_ids[:6], view.corners_px[:6], 2, view.image_size)
    with pytest.raises(ExtrinsicsError, match="6 board corners seen"):
        extrinsics_from_board(intrinsics, spec, [(covered, T_board)])


# -- hand-eye -------------------------------------------------------------------------------------------
def _hand_eye_poses(rng: np.random.Generator, count: int, turn_deg: float):
    T_cam = np.eye(4)
    T_cam[:3, :3] = axis_angle(np.array([1.0, -0.3, 0.2]), 2.2)
    T_cam[:3, 3] = (0.7, 0.4, 0.45)
    T_marker_to_gripper = np.eye(4)
    T_marker_to_gripper[:3, :3] = axis_angle(np.array([0.0, 1.0, 0.0]), 0.4)
    T_marker_to_gripper[:3, 3] = (0.01, 0.0, 0.03)
    grippers, markers = [], []
    for _ in range(count):
        T_g = np.eye(4)
        T_g[:3, :3] = axis_angle(rng.normal(size=3), math.radians(rng.uniform(0.3, 1.0) * turn_deg))
        T_g[:3, 3] = rng.uniform([0.15, -0.15, 0.05], [0.3, 0.15, 0.25])
        grippers.append(T_g)
        markers.append(np.linalg.inv(T_cam) @ T_g @ T_marker_to_gripper)
    return T_cam, T_marker_to_gripper, grippers, markers


def test_hand_eye_recovers_the_camera_and_the_marker_on_the_gripper() -> None:
    T_cam, T_marker, grippers, markers = _hand_eye_poses(np.random.default_rng(2), 8, 40.0)
    result = extrinsics_hand_eye(grippers, markers)
    assert pose_error(result.T_camera_to_base, T_cam)[0] < 0.1 and pose_error(result.T_camera_to_base, T_cam)[1] < 0.01
    assert result.T_marker_to_gripper is not None and pose_error(result.T_marker_to_gripper, T_marker)[0] < 0.1
    with pytest.raises(ExtrinsicsError, match="at least 5"):
        extrinsics_hand_eye(grippers[:3], markers[:3])
    _, _, still, still_markers = _hand_eye_poses(np.random.default_rng(3), 8, 5.0)
    with pytest.raises(ExtrinsicsError, match="turn the wrist"):
        extrinsics_hand_eye(still, still_markers)
    moved = [m.copy() for m in markers]
    moved[4][:3, 3] += (0.02, 0.0, 0.0)            # the marker slipped on the gripper at one pose
    with pytest.raises(ExtrinsicsError, match="disagree"):
        extrinsics_hand_eye(grippers, moved)


def test_hand_eye_from_a_board_on_the_simulated_gripper(arm) -> None:
    """The camera's pose from a board plate on the gripper at random arm poses, through the same
    detection and hand-eye fit as a real camera's pictures: against the scene camera. A set whose
    poses disagree beyond the limits is refused, never a pose."""
    renderer, camera = arm
    intrinsics = calibrate_in_sim(renderer, camera, np.random.default_rng(11), views=16).intrinsics
    try:
        run = hand_eye_in_sim(renderer, camera, intrinsics, np.random.default_rng(4))
    except ExtrinsicsError as exc:
        # the Panda's camera stands ~1 m off: its board poses are noisier (see the bench)
        assert renderer.profile.name == "panda" and "disagree" in str(exc)
        return
    assert run.poses_seen >= 5 and run.extrinsics.method == "hand-eye"
    mm, deg = pose_error(run.extrinsics.T_camera_to_base, camera.T_camera_to_base())
    assert mm < 5.0 and deg < 0.5, f"camera pose {mm:.1f} mm, {deg:.2f}° off"
    board_mm, _ = pose_error(run.extrinsics.T_marker_to_gripper, run.T_board_to_gripper_true)
    assert board_mm < 10.0
    if renderer.profile.name == "px100":
        assert mm < 3.0 and run.poses_seen >= 16


# -- the saved profile ----------------------------------------------------------------------------------
def _profile() -> CameraProfile:
    from handteach.vision.extrinsics import Extrinsics

    T = np.eye(4)
    T[:3, :3] = axis_angle(np.array([1.0, 0.2, 0.0]), 2.0)
    T[:3, 3] = (0.6, 0.4, 0.4)
    K = np.array([[579.4, 0.0, 319.5], [0.0, 579.3, 239.5], [0.0, 0.0, 1.0]])
    return CameraProfile("bench cam", "sim:workspace", INTRINSICS_BOARD,
                         Intrinsics(640, 480, K, np.array([0.01, -0.02, 0.0, 0.0, 0.0]), 0.08, (0.07, 0.09),
                                    (25.0, 30.0)),
                         Extrinsics(T, "board", 0.2, (0.3,), (0.0,), 1.2, 0.1), "px100")


def test_the_profile_round_trips(tmp_path) -> None:
    saved = _profile()
    save_camera_profile(saved, tmp_path)
    loaded = load_camera_profile("bench cam", tmp_path)
    assert np.array_equal(loaded.intrinsics.K, saved.intrinsics.K)
    assert np.array_equal(loaded.intrinsics.dist, saved.intrinsics.dist)
    assert loaded.extrinsics is not None and saved.extrinsics is not None
    assert np.array_equal(loaded.extrinsics.T_camera_to_base, saved.extrinsics.T_camera_to_base)
    assert (loaded.name, loaded.camera, loaded.board, loaded.robot) == (saved.name, saved.camera, saved.board, "px100")


@pytest.mark.parametrize("damage, words", [
    (lambda raw: raw["intrinsics"]["K"][0].__setitem__(0, 600.0), "checksum"),
    (lambda raw: raw.pop("extrinsics"), "checksum"),
    (lambda raw: raw.__setitem__("version", 9), "version 9"),
])
def test_a_damaged_profile_is_refused_by_name(tmp_path, damage, words) -> None:
    path = save_camera_profile(_profile(), tmp_path)
    raw = json.loads(path.read_text())
    damage(raw)
    path.write_text(json.dumps(raw))
    with pytest.raises(CameraProfileError, match=f"'bench cam' is damaged: .*{words}"):
        load_camera_profile("bench cam", tmp_path)


def test_a_cut_short_or_resealed_bad_profile_is_refused_by_name(tmp_path) -> None:
    from handteach.vision.camera_profile import _digest

    path = save_camera_profile(_profile(), tmp_path)
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(CameraProfileError, match="'bench cam' is damaged: not readable JSON"):
        load_camera_profile("bench cam", tmp_path)
    raw = _profile().to_json()
    raw["extrinsics"]["T_camera_to_base"][0][0] = 5.0     # not a rotation, checksum made to match
    raw["sha256"] = _digest(raw)
    camera_profile_path("bench cam", tmp_path).write_text(json.dumps(raw))
    with pytest.raises(CameraProfileError, match="'bench cam' is damaged: T_camera_to_base is not a rigid"):
        load_camera_profile("bench cam", tmp_path)
    with pytest.raises(CameraProfileError, match="no camera calibration named 'other'"):
        load_camera_profile("other", tmp_path)
