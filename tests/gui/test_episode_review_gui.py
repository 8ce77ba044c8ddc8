"""Episode review through the window: scrub, trim, tag, note and delete-last; the recording
on disk stays byte for byte the same."""

from __future__ import annotations

import hashlib

import numpy as np
from PySide6 import QtCore

from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.store import DemoLibrary, read_demonstration, write_demonstration


def _write(library: DemoLibrary, name: str, rng) -> Demonstration:
    profile = load_profile("px100")
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now", nominal_rate_hz=30.0))
    q = profile.home_rad.copy()
    for k in range(int(rng.integers(40, 90))):
        q = np.clip(q + rng.normal(0, 0.03, profile.dof), profile.lower_rad, profile.upper_rad)
        demo.append(DemoStep(k / 30.0, q.copy(), False))
    write_demonstration(library.path_of(name), demo)
    return demo


def test_review_in_the_window(main_window, qtbot) -> None:
    w = main_window
    rng = np.random.default_rng(3)
    library = DemoLibrary()
    demo = _write(library, "older", rng)
    import os

    os.utime(library.path_of("older"), ns=(10**18, 10**18))
    _write(library, "newest", rng)
    digest = hashlib.sha256(library.path_of("older").read_bytes()).hexdigest()
    w.demos_panel.refresh_requested.emit()
    qtbot.waitUntil(lambda: w.demos_panel.names() == ["newest", "older"], timeout=5000)
    panel = w.demos_panel
    review = panel.review
    panel.list.setCurrentRow(panel.names().index("older"))
    qtbot.waitUntil(lambda: review.timeline.maximum() == len(demo.steps) - 1, timeout=5000)

    # scrubbing shows the pose at the cursor as the ghost arm
    with qtbot.waitSignal(w.control_worker.preview_ready, timeout=5000) as shown:
        review.timeline.setValue(len(demo.steps) // 2)
    from handteach.robot.kinematics import RobotModel

    model = RobotModel(load_profile("px100"))
    ee = model.profile.ee_frame
    expected = model.frame_pose(demo.steps[len(demo.steps) // 2].q_rad, ee)
    assert np.allclose(shown.args[0][ee], expected)

    start_index, end_index = 5, len(demo.steps) - 6
    review.timeline.setValue(start_index)
    review.start_button.click()
    review.timeline.setValue(end_index)
    review.end_button.click()
    review.tag_combo.setCurrentIndex(review.tag_combo.findData("success"))
    review.note_edit.setText("clean pick")
    review.save_button.click()
    qtbot.waitUntil(lambda: library.review("older").note == "clean pick", timeout=5000)
    saved = library.review("older")
    assert saved.tag == "success"
    assert saved.trim_s == (demo.steps[start_index].t_s, demo.steps[end_index].t_s)
    qtbot.waitUntil(lambda: "[success]" in panel.list.item(panel.names().index("older")).text(), timeout=5000)
    trimmed, _ = library.load_reviewed("older")
    assert len(trimmed.steps) == end_index - start_index + 1
    assert hashlib.sha256(library.path_of("older").read_bytes()).hexdigest() == digest
    assert len(read_demonstration(library.path_of("older")).steps) == len(demo.steps)

    # one key drops the newest recording, recoverably
    w.activateWindow()
    qtbot.keyClick(w, QtCore.Qt.Key.Key_Backspace)
    qtbot.waitUntil(lambda: panel.names() == ["older"], timeout=5000)
    assert (library.deleted_folder / "newest.mcap").is_file()


def test_p_refuses_a_path_through_the_platform_and_marks_the_step(main_window, qtbot) -> None:
    """P on a demonstration through Seed B's platform: refused before any motion, the step named
    in the status bar and marked on the path in the 3D view."""
    from gui_helpers import arm_q

    w = main_window
    profile = load_profile("px100")
    library = DemoLibrary()
    rng = np.random.default_rng(8)
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now"))
    bad = int(rng.integers(3, 8))
    for k in range(10):
        q = np.array([-1.0 + 0.02 * k, -0.2, -0.2, 0.0])
        if k == bad:
            q = np.array([0.723, 0.145, 0.89, -0.824])      # the gripper inside the platform
        demo.append(DemoStep(0.1 * k, q, False))
    write_demonstration(library.path_of("through"), demo)
    w.demos_panel.refresh_requested.emit()
    qtbot.waitUntil(lambda: w.demos_panel.names() == ["through"], timeout=5000)
    w.demos_panel.list.setCurrentRow(0)
    qtbot.waitUntil(lambda: w._can_play, timeout=5000)
    # the operator slows replays down first: the player takes the new speed
    w.demos_panel.review.speed_spin.setValue(50)
    qtbot.waitUntil(lambda: w.control_worker.teach.player.options.speed_scale == 0.5, timeout=3000)
    before = arm_q(w)
    with qtbot.waitSignal(w.control_worker.preflight_marker, timeout=15000,
                          check_params_cb=lambda marker: marker is not None) as marked:
        w.press_key("p")
    position, why = marked.args[0]
    assert f"step {bad}" in why and "collision" in why
    from handteach.robot.kinematics import RobotModel

    assert np.allclose(position, RobotModel(profile).frame_position(demo.steps[bad].q_rad))
    assert "preflight refused" in w.control_worker.teach.snapshot().message
    qtbot.waitUntil(lambda: w.robot_view.marker is not None, timeout=3000)
    # no approach began: the first pose needs the waist at -1 rad, the arm's waist stays where it was
    # (the other joints may still be settling from the connect)
    assert abs(arm_q(w)[0] - before[0]) < 0.01 and abs(demo.steps[0].q_rad[0] - before[0]) > 0.5
    # and the refusal is logged beside the recording
    qtbot.waitUntil(lambda: bool(library.review("through").replays), timeout=3000)
    logged = library.review("through").replays[-1]
    assert logged["ok"] is False and logged["preflight"]["problems"][0]["step"] == bad
