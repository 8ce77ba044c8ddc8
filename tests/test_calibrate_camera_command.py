"""``handteach calibrate-camera``: the simulated camera end to end (--json, against the scene's
camera), a video of board views plus a picture of the board on the table (the path a real
camera's frames take), the printable board, and refusals before anything opens."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from handteach.cli import main
from handteach.devices.cameras.sim_calibration import TABLE_BOARDS, SimBoardCamera, held_board_poses
from handteach.devices.cameras.sim_render import SimSceneRenderer
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.vision.camera_profile import load_camera_profile
from handteach.vision.charuco import DEFAULT_BOARD_TEXT, board_on_table, parse_board_spec, pdf_page_size_m


@pytest.fixture
def data_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("HANDTEACH_DATA_DIR", str(tmp_path / "data"))
    return tmp_path / "data"


def test_the_simulated_camera_is_calibrated_and_saved(data_dir, capsys) -> None:
    assert main(["calibrate-camera", "--camera", "sim:workspace", "--robot", "px100", "--save", "sim px100",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert abs(report["truth"]["fx_err_pct"]) < 1.0
    assert report["truth"]["extrinsics_err_mm"] < 5.0 and report["truth"]["extrinsics_err_deg"] < 0.5
    assert len(report["intrinsics"]["per_view_rms_px"]) == report["views_kept"] >= 20
    profile = load_camera_profile("sim px100", data_dir / "calibrations" / "cameras")
    assert profile.extrinsics is not None and profile.robot == "px100"


def test_a_video_of_board_views_and_a_picture_of_it_on_the_table(data_dir, tmp_path, capsys) -> None:
    profile, scene = load_profile("px100"), load_scene("seed_b")
    camera = scene.camera("workspace")
    spec = parse_board_spec(DEFAULT_BOARD_TEXT)
    layout = TABLE_BOARDS["px100"]
    (center, yaw), = layout.placements[:1]
    video = tmp_path / "board.avi"
    with SimSceneRenderer(profile, scene) as renderer:
        board = SimBoardCamera(renderer, spec)
        writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (640, 480))
        assert writer.isOpened()
        for image in board.images(camera, held_board_poses(camera, spec, 20, np.random.default_rng(8))):
            writer.write(image)
        writer.release()
        table_spec = parse_board_spec(layout.board)
        cv2.imwrite(str(tmp_path / "table.png"),
                    SimBoardCamera(renderer, table_spec).image(camera, board_on_table(table_spec, center, yaw)[0]))
    assert main(["calibrate-camera", "--camera", str(video), "--views", "20", "--table-board", layout.board,
                 "--table-view", f"{tmp_path / 'table.png'}@{center[0]},{center[1]},{math.degrees(yaw)}",
                 "--save", "from video", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["views_kept"] == 20
    assert abs(report["intrinsics"]["fx"] / camera.K()[0, 0] - 1) < 0.01
    T = np.array(report["extrinsics"]["T_camera_to_base"])
    assert np.linalg.norm(T[:3, 3] - camera.T_camera_to_base()[:3, 3]) < 0.005


def test_a_video_with_too_few_views_is_refused_with_what_to_do(data_dir, tmp_path, capsys) -> None:
    profile, scene = load_profile("px100"), load_scene("seed_b")
    camera = scene.camera("workspace")
    spec = parse_board_spec(DEFAULT_BOARD_TEXT)
    video = tmp_path / "few.avi"
    with SimSceneRenderer(profile, scene) as renderer:
        writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (640, 480))
        for image in SimBoardCamera(renderer, spec).images(camera, held_board_poses(camera, spec, 4,
                                                                                    np.random.default_rng(9))):
            writer.write(image)
        writer.release()
    assert main(["calibrate-camera", "--camera", str(video)]) == 1
    err = capsys.readouterr().err
    assert "4 views (at least 10)" in err and "nothing saved" in err
    assert not (data_dir / "calibrations" / "cameras").exists() or \
        not list((data_dir / "calibrations" / "cameras").iterdir())


def test_the_board_is_written_to_print(tmp_path, capsys) -> None:
    assert main(["calibrate-camera", "--write-board", str(tmp_path / "board.pdf")]) == 0
    assert pdf_page_size_m((tmp_path / "board.pdf").read_bytes()) == pytest.approx((0.297, 0.210))
    assert "check that a square measures 33 mm" in capsys.readouterr().out
    assert main(["calibrate-camera", "--write-board", str(tmp_path / "board.png"), "--board", "6x4:60:45"]) == 0
    assert cv2.imread(str(tmp_path / "board.png")).shape[:2] == (4 * 120 + 2 * 20, 6 * 120 + 2 * 20)


@pytest.mark.parametrize("argv, words", [
    (["--board", "7x5:35"], "COLSxROWS:SQUARE_MM:MARKER_MM"),
    (["--camera", "bogus"], "not one of"),
    (["--table-view", "table.png"], "IMAGE@X,Y,YAW_DEG"),
    (["--views", "3"], "at least 10"),
    (["--timeout", "-1"], "--timeout -1"),
    (["--robot", "no-such-arm"], "no-such-arm"),
    (["--save", "../x"], "not a usable name"),
    (["--write-board", "board.pdf", "--board", "9x7:40:30"], "does not fit"),
])
def test_bad_arguments_are_refused_before_a_camera_opens(data_dir, capsys, argv, words) -> None:
    assert main(["calibrate-camera", *argv]) == 2
    assert words in capsys.readouterr().err
