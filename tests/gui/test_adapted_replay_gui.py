"""P in the window adapts the selected demonstration to where the objects are now: after the cube
(and its platform) moved, the replay grasps the moved cube, shown first as the green path in the 3D
view; with "Replay the joints as recorded" it goes where the cube stood when it was taught. A cube
out of reach refuses P by name and nothing moves. The pace choice changes how long a replay takes
on the arm's own clock."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from gui_helpers import arm_q  # noqa: E402

from handteach.robot.kinematics import RobotModel  # noqa: E402
from handteach.robot.profile import load_profile  # noqa: E402
from handteach.robot.scene import load_scene  # noqa: E402
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep  # noqa: E402
from handteach.teach.machine import TeachState  # noqa: E402
from handteach.teach.store import DemoLibrary, write_demonstration  # noqa: E402

CUBE_SHIFT_M = np.array([0.0, -0.06, 0.0])   # the cube and its platform, towards the arm's middle


@pytest.fixture(scope="module")
def taught_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Seed B's pick-and-place taught by the demo hand through the joint mapping (headless)."""
    from handteach.runs.validation import record_demonstration

    path, _ = record_demonstration(load_profile("px100"), load_scene("seed_b"), tmp_path_factory.mktemp("taught"),
                                   stem="pick")
    return Path(path)


def _wait_arm_still(w, qtbot) -> None:
    """The arm's homing after the connect has ended (a replay started meanwhile fights it)."""
    qtbot.waitUntil(lambda: not w.device_worker.device.state().moving, timeout=10000)


def _add_to_library(path: Path, name: str) -> None:
    target = DemoLibrary().path_of(name)
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(path, target)


def _select_only(w, qtbot, name: str) -> None:
    w.demos_panel.refresh_requested.emit()
    qtbot.waitUntil(lambda: name in w.demos_panel.names(), timeout=5000)
    w.demos_panel.list.setCurrentRow(w.demos_panel.names().index(name))
    qtbot.waitUntil(lambda: w._can_play and w.control_worker.teach.snapshot().selected == name, timeout=5000)


def _place_cube(w, qtbot, shift_m: np.ndarray, on_platform: bool = True) -> np.ndarray:
    """The cube (and its platform with it) moved by shift_m in the window's simulator, as they were
    placed by the scene turned; the cube's centre."""
    scene = load_scene("seed_b")
    device = w.device_worker.device
    if on_platform:
        platform = scene.get("platform")
        device.reset_object("platform", np.asarray(platform.position_m) + shift_m, platform.yaw_rad)
    cube = scene.get("cube")
    device.reset_object("cube", np.asarray(cube.position_m) + shift_m, cube.yaw_rad)   # shifted, not turned
    qtbot.wait(500)   # the cube settles
    return np.asarray(device.object_pose("cube")[0], dtype=float)


def _replay_and_find_the_grasp(w, qtbot) -> tuple[np.ndarray | None, object]:
    """P, then where the gripper was when it began to close; and the replay's result."""
    device = w.device_worker.device
    model = RobotModel(device.profile)
    open_m = device.profile.gripper.open_width_m
    teach = w.control_worker.teach
    closing: list[np.ndarray] = []

    def watch() -> bool:
        state = device.state()
        if not closing and state.gripper_width_m < open_m - 0.004 and teach.state is TeachState.PLAYING \
                and teach.snapshot().phase == "steps":
            closing.append(model.frame_position(state.q_rad))
        return teach.state is TeachState.IDLE and teach.last_result is not None

    _wait_arm_still(w, qtbot)
    w.press_key("p")
    qtbot.waitUntil(lambda: teach.state is TeachState.PLAYING, timeout=15000)
    qtbot.waitUntil(watch, timeout=90000)
    return (closing[0] if closing else None), teach.last_result


def test_p_adapts_to_the_moved_cube_and_the_check_box_replays_as_recorded(main_window, qtbot, taught_file) -> None:
    w = main_window
    _add_to_library(taught_file, "pick")
    scene = load_scene("seed_b")
    recorded_cube_m = np.asarray(scene.get("cube").position_m)
    moved_cube_m = _place_cube(w, qtbot, CUBE_SHIFT_M)
    assert not w.settings.replay_as_recorded and w.settings.replay_timing == "recorded"

    # selected: the adapted path is drawn beside the recorded one before anything moves
    with qtbot.waitSignal(w.control_worker.adapted_path_ready, timeout=20000,
                          check_params_cb=lambda points, _how: points is not None):
        _select_only(w, qtbot, "pick")
    qtbot.waitUntil(lambda: w.robot_view.adapted_path_m is not None, timeout=3000)
    assert "adapted" in w.path_legend.text() and "moved 60 mm and turned +0°" in w.path_legend.text()
    adapted_path = w.robot_view.adapted_path_m
    assert np.min(np.linalg.norm(adapted_path[:, :2] - moved_cube_m[:2], axis=1)) < 0.015
    assert w.robot_view.path_points_m is not None, "the recorded path stays drawn"

    grasp_m, result = _replay_and_find_the_grasp(w, qtbot)
    assert result.ok, result.failed
    assert grasp_m is not None, "the gripper never closed"
    assert np.linalg.norm(grasp_m[:2] - moved_cube_m[:2]) < 0.015, (grasp_m, moved_cube_m)
    qtbot.wait(500)
    target_m = np.asarray(scene.target.position_m)
    cube_now_m = np.asarray(w.device_worker.device.object_pose("cube")[0])
    assert np.linalg.norm(cube_now_m[:2] - target_m[:2]) <= scene.target_tolerance_m, "the moved cube was placed"

    # the check box: the recorded joints, to where the cube stood when it was taught (the cube and its
    # platform are set out of the recorded path's way, and out of reach: adapted, P would be refused)
    moved_cube_m = _place_cube(w, qtbot, np.array([0.28, 0.25, 0.0]))
    w.demos_panel.review.as_recorded_check.setChecked(True)
    assert w.settings.replay_as_recorded
    qtbot.waitUntil(lambda: w.robot_view.adapted_path_m is None and "as recorded" in w.path_legend.text(),
                    timeout=20000)
    grasp_m, result = _replay_and_find_the_grasp(w, qtbot)
    assert grasp_m is not None, f"the gripper never closed ({result.failed})"
    assert np.linalg.norm(grasp_m[:2] - recorded_cube_m[:2]) < 0.015, (grasp_m, recorded_cube_m)
    assert np.linalg.norm(grasp_m[:2] - moved_cube_m[:2]) > 0.04


def test_a_cube_out_of_reach_refuses_p_by_name_and_nothing_moves(main_window, qtbot, taught_file) -> None:
    w = main_window
    _add_to_library(taught_file, "pick")
    cube = load_scene("seed_b").get("cube")
    far_m = np.array([0.45, 0.40, cube.size_m[2] / 2])     # on the table, far beyond the arm's reach
    _place_cube(w, qtbot, far_m - np.asarray(cube.position_m), on_platform=False)
    _select_only(w, qtbot, "pick")
    qtbot.waitUntil(lambda: "P refused" in w.path_legend.text(), timeout=20000)
    qtbot.waitUntil(lambda: not w.device_worker.device.state().moving, timeout=5000)
    before = arm_q(w)
    messages: list[str] = []
    w.control_worker.message.connect(lambda _level, text: messages.append(text))
    w.press_key("p")
    qtbot.waitUntil(lambda: any("P refused" in m for m in messages), timeout=20000)
    refusal = next(m for m in messages if "P refused" in m)
    assert "out of reach" in refusal and "step" in refusal and "nothing moved" in refusal
    qtbot.waitUntil(lambda: "P refused" in w.statusBar().currentMessage(), timeout=3000)
    qtbot.wait(1000)
    assert w.control_worker.teach.state is TeachState.IDLE
    assert np.max(np.abs(arm_q(w) - before)) < 0.005, "the arm moved after a refused P"
    logged = DemoLibrary().review("pick").replays[-1]
    assert logged["ok"] is False and logged["failed"].startswith("not adapted")


def _sparse_demo(name: str) -> None:
    """Ten small steps 0.1 s apart, no grasp: nothing to adapt."""
    profile = load_profile("px100")
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now"))
    for k in range(10):
        demo.append(DemoStep(0.1 * k, np.array([-1.0 + 0.02 * k, -0.2, -0.2, 0.0]), False))
    write_demonstration(DemoLibrary().path_of(name), demo)


def _replay_duration_s(w, qtbot) -> tuple[float, str]:
    """How long the replay's steps took on the simulator's clock; and how P said it plays."""
    device = w.device_worker.device
    teach = w.control_worker.teach
    marks: dict[str, float] = {}
    said: list[str] = []

    def on_teach(snapshot) -> None:
        if snapshot.state is TeachState.PLAYING and snapshot.message.startswith("playing "):
            said.append(snapshot.message)
        if snapshot.phase == "steps" and "start" not in marks:
            marks["start"] = device.sim_time_s
        if snapshot.state is TeachState.IDLE and "start" in marks and "end" not in marks:
            marks["end"] = device.sim_time_s

    _wait_arm_still(w, qtbot)
    w.control_worker.teach_changed.connect(on_teach)
    try:
        w.press_key("p")
        try:
            qtbot.waitUntil(lambda: "end" in marks, timeout=60000)
        except Exception as exc:
            raise AssertionError(f"{teach.snapshot()} {marks} {teach.last_result}") from exc
    finally:
        w.control_worker.teach_changed.disconnect(on_teach)
    assert teach.last_result is not None and teach.last_result.ok, teach.last_result.failed
    return marks["end"] - marks["start"], said[0] if said else ""


def test_the_pace_choice_sets_how_long_a_replay_takes(main_window, qtbot) -> None:
    w = main_window
    _sparse_demo("sparse")
    _select_only(w, qtbot, "sparse")
    recorded_s, said = _replay_duration_s(w, qtbot)
    # a recording that never grasps replays as recorded, and says so
    assert "as recorded" in said and "never grasps" in said, said
    w.demos_panel.review.timing_combo.setCurrentIndex(w.demos_panel.review.timing_combo.findData("fixed"))
    qtbot.waitUntil(lambda: w.control_worker.teach.player.options.timing == "fixed", timeout=3000)
    assert w.settings.replay_timing == "fixed"
    fixed_s, _ = _replay_duration_s(w, qtbot)
    # 9 intervals of 0.1 s as recorded; 9 steps of 0.6 s at Seed B's pace
    assert recorded_s < 2.5, recorded_s
    assert fixed_s > 9 * 0.6 - 0.3 and fixed_s > 2.5 * recorded_s, (recorded_s, fixed_s)


def test_the_replay_choices_are_remembered(main_window, qtbot) -> None:
    from handteach.gui.settings import load_settings, save_settings

    w = main_window
    w.demos_panel.review.as_recorded_check.setChecked(True)
    w.demos_panel.review.timing_combo.setCurrentIndex(w.demos_panel.review.timing_combo.findData("fixed"))
    save_settings(w.settings)
    again = load_settings()
    assert again.replay_as_recorded and again.replay_timing == "fixed"
