"""The operator window: keys drive teaching from any widget, playback moves the sim arm,
Stop halts it, the device panel connects and reports errors, closing ends every thread."""

from __future__ import annotations

import time

import numpy as np
import pytest
from gui_helpers import arm_q, wait_threads_gone
from PySide6 import QtCore

from handteach.mapping.calibration import CalibrationPrompt

pytest.importorskip("pytestqt")


def _key(qtbot, widget, key) -> None:
    widget.setFocus()
    qtbot.keyClick(widget, key)


def _focus_targets(window) -> list:
    # the widgets an operator is likely to have clicked last
    return [window.robot_view, window.demos_panel.list, window.source_panel.combo, window.source_panel.path_edit]


def test_keys_drive_recording_play_loop_stop_from_any_widget(main_window, qtbot) -> None:
    w = main_window
    targets = _focus_targets(w)
    w.start_source("demo")
    # the demo hand comes up after a one-second fist; wait for live control
    qtbot.waitUntil(lambda: w._control.control_active, timeout=40000)   # arms on the act's fist

    # R (3D view focused) starts a recording; buttons and overlay follow
    _key(qtbot, targets[0], QtCore.Qt.Key.Key_R)
    qtbot.waitUntil(lambda: w._teach_state == "Recording", timeout=3000)
    assert w.camera_view.overlay.state == "Recording"
    assert w.mode_indicator.state.teach == "Recording"
    assert "Stop recording" in w.teach_controls.record_button.text()
    assert not w.teach_controls.play_button.isEnabled()
    qtbot.waitUntil(lambda: w._steps >= 20, timeout=10000)
    assert w.camera_view.overlay.steps >= 1

    # R again (demos list focused) ends it; the new demonstration is listed and selected
    _key(qtbot, targets[1], QtCore.Qt.Key.Key_R)
    qtbot.waitUntil(lambda: w._teach_state == "Idle" and w._can_play, timeout=5000)
    qtbot.waitUntil(lambda: len(w.demos_panel.names()) == 1, timeout=5000)
    assert w.teach_controls.play_button.isEnabled()
    # the selected demonstration's end-effector path is drawn in the 3D view
    qtbot.waitUntil(lambda: w.robot_view.path_points_m is not None, timeout=3000)

    # L toggles the loop from a combo box and from the 3D view
    _key(qtbot, targets[2], QtCore.Qt.Key.Key_L)
    qtbot.waitUntil(lambda: w.camera_view.overlay.loop, timeout=3000)
    assert w.teach_controls.loop_button.isChecked()
    _key(qtbot, targets[0], QtCore.Qt.Key.Key_L)
    qtbot.waitUntil(lambda: not w.camera_view.overlay.loop, timeout=3000)

    # the hand lets go; put the arm far from the recording's first pose
    w.stop_source()
    device = w.device_worker.device
    qtbot.wait(200)
    device.set_joint_positions_now(device.profile.sleep_rad)
    q_before = arm_q(w)

    # P (demos list focused) plays: the sim arm moves
    _key(qtbot, targets[1], QtCore.Qt.Key.Key_P)
    qtbot.waitUntil(lambda: w._teach_state == "Playing", timeout=3000)
    assert w.camera_view.overlay.state.startswith("Playing")
    assert not w.teach_controls.record_button.isEnabled()
    qtbot.waitUntil(lambda: np.max(np.abs(arm_q(w) - q_before)) > 0.15, timeout=5000)
    assert device.state().moving

    # Space (3D view focused) stops it: within 100 ms the arm no longer moves
    _key(qtbot, targets[0], QtCore.Qt.Key.Key_Space)
    t_stop = time.monotonic()
    while time.monotonic() - t_stop < 0.1:
        qtbot.wait(5)
    q_100ms = arm_q(w)
    qtbot.wait(400)
    assert np.max(np.abs(arm_q(w) - q_100ms)) < 0.01, "the arm still moved after Stop"
    qtbot.waitUntil(lambda: w._teach_state == "Idle", timeout=3000)
    assert w.teach_controls.play_button.isEnabled()


def test_escape_ends_a_recording_and_stops_playback_from_a_text_field(main_window, qtbot) -> None:
    w = main_window
    w.start_source("demo")
    qtbot.waitUntil(lambda: w._control.control_active, timeout=40000)   # arms on the act's fist
    _key(qtbot, w.robot_view, QtCore.Qt.Key.Key_R)
    qtbot.waitUntil(lambda: w._steps >= 10, timeout=10000)
    # Esc works while a text field has focus (letters there would go to the text)
    w.source_panel.combo.setCurrentIndex(w.source_panel.combo.findData("video"))
    _key(qtbot, w.source_panel.path_edit, QtCore.Qt.Key.Key_Escape)
    qtbot.waitUntil(lambda: w._teach_state == "Idle" and w._can_play, timeout=5000)
    w.stop_source()
    qtbot.wait(200)
    device = w.device_worker.device
    device.set_joint_positions_now(device.profile.sleep_rad)
    q_before = arm_q(w)
    w.teach_controls.play_button.click()
    qtbot.waitUntil(lambda: np.max(np.abs(arm_q(w) - q_before)) > 0.15, timeout=5000)
    _key(qtbot, w.demos_panel.list, QtCore.Qt.Key.Key_Escape)
    qtbot.waitUntil(lambda: w._teach_state == "Idle", timeout=3000)
    q_stopped = arm_q(w)
    qtbot.wait(400)
    assert np.max(np.abs(arm_q(w) - q_stopped)) < 0.01


def test_device_panel_disconnect_connect_and_an_induced_error(main_window, qtbot) -> None:
    w = main_window
    panel = w.device_panel
    panel.disconnect_button.click()
    qtbot.waitUntil(lambda: w.device_worker.device is None and panel.connect_button.isEnabled(), timeout=5000)
    assert panel.status_label.text() == "disconnected"
    assert wait_threads_gone() == []      # the physics thread ended with the connection
    qtbot.waitUntil(lambda: w.mode_indicator.state.device == "disconnected", timeout=2000)

    panel.connect_button.click()
    qtbot.waitUntil(lambda: w.device_worker.device is not None and panel.disconnect_button.isEnabled(),
                    timeout=10000)
    qtbot.waitUntil(lambda: w.mode_indicator.state.device in ("connected", "moving"), timeout=3000)

    # the arm faults: the state read fails on the device thread
    device = w.device_worker.device

    def broken_state():
        raise RuntimeError("servo 2 overload")

    device.state = broken_state
    qtbot.waitUntil(lambda: "servo 2 overload" in panel.error_text, timeout=5000)
    assert "servo 2 overload" in w.banner.text() and w.banner.isVisible()
    qtbot.waitUntil(lambda: w.mode_indicator.state.device == "error", timeout=2000)
    qtbot.waitUntil(lambda: w.device_worker.device is None, timeout=5000)


def test_missing_camera_and_missing_video_are_messages(main_window, qtbot) -> None:
    w = main_window
    w.start_source("webcam:7")
    qtbot.waitUntil(lambda: w.tracking_worker is None and "camera 7" in (w.camera_view.message or ""),
                    timeout=10000)
    assert w.banner.isVisible()
    w.start_source("/nonexistent/hand.mp4")
    qtbot.waitUntil(lambda: w.tracking_worker is None and "no such file" in (w.camera_view.message or ""),
                    timeout=5000)
    assert w.source_panel.start_button.isEnabled()


def test_default_source_falls_back_to_the_demo_hand_without_a_camera(qtbot, monkeypatch) -> None:
    from handteach.gui import tracking_worker
    from handteach.gui.main_window import MainWindow

    monkeypatch.setattr(tracking_worker, "AUTO_CAMERA", "webcam:9")   # a camera index no machine here has
    window = MainWindow(robot="px100", connect=False, start_source=True)
    qtbot.addWidget(window)
    window.show()
    assert window.source_spec == "auto", "a fresh user starts on the default source"
    qtbot.waitUntil(lambda: window.camera_view.frames_shown > 5, timeout=10000)
    assert window.active_source_spec == "demo"
    # the panel names what runs, not the choice "Webcam 0, else the demo hand"
    qtbot.waitUntil(lambda: "demo hand" in window.source_panel.active_text, timeout=3000)
    assert "no camera found" in window.source_panel.active_text
    assert not window.banner.isVisible(), "a missing camera is no error when the demo hand stands in"
    window.close()
    assert not wait_threads_gone()


def test_closing_while_tracking_ends_every_thread(qtbot) -> None:
    from handteach.gui.main_window import MainWindow

    window = MainWindow(robot="px100", source="demo", connect=True, start_source=True)
    qtbot.addWidget(window)
    window.show()
    qtbot.waitUntil(lambda: window.camera_view.frames_shown > 5 and window.device_worker.device is not None,
                    timeout=10000)
    tracker = window.tracking_worker
    assert tracker is not None and tracker.running
    window.close()
    assert not tracker.running
    assert not window.device_worker._thread.isRunning()
    assert not window.control_worker._thread.isRunning()
    assert wait_threads_gone() == []


def test_letters_typed_into_a_text_field_stay_text(main_window, qtbot) -> None:
    w = main_window
    w.source_panel.combo.setCurrentIndex(w.source_panel.combo.findData("video"))
    _key(qtbot, w.source_panel.path_edit, QtCore.Qt.Key.Key_R)
    qtbot.keyClicks(w.source_panel.path_edit, "pl")
    qtbot.wait(200)
    assert w.source_panel.path_edit.text().lower() == "rpl"
    assert w._teach_state == "Idle" and not w._loop


def _pane_std(image, widget, window) -> float:
    from PySide6 import QtGui

    image = image.convertToFormat(QtGui.QImage.Format.Format_RGB888)
    array = np.frombuffer(image.constBits(), np.uint8).reshape(image.height(), image.bytesPerLine())
    array = array[:, : image.width() * 3].reshape(image.height(), image.width(), 3)
    top_left = widget.mapTo(window, widget.rect().topLeft())
    crop = array[top_left.y(): top_left.y() + widget.height(), top_left.x(): top_left.x() + widget.width()]
    return float(crop.std())


def test_screenshot_while_tracking_shows_camera_and_3d(main_window, qtbot, tmp_path) -> None:
    w = main_window
    w.start_source("demo")
    qtbot.waitUntil(lambda: w._control.control_active and w.camera_view.frames_shown > 30, timeout=10000)
    image = w.grab_window()
    path = tmp_path / "window.png"
    assert image.save(str(path)) and path.stat().st_size > 10_000
    assert _pane_std(image, w.camera_view, w) > 10, "camera pane blank"
    assert _pane_std(image, w.robot_view, w) > 10, "3D pane blank"
    # the skeleton is drawn: the camera pane differs from the same frame without the hand
    assert w.camera_view.overlay.hand_found


def test_demos_panel_rename_delete_and_settings_remembered(main_window, qtbot) -> None:
    from handteach.gui.settings import load_settings

    w = main_window
    w.start_source("demo")
    qtbot.waitUntil(lambda: w._control.control_active, timeout=40000)   # arms on the act's fist
    w.press_key("r")
    qtbot.waitUntil(lambda: w._steps >= 5, timeout=10000)
    w.press_key("r")
    qtbot.waitUntil(lambda: len(w.demos_panel.names()) == 1, timeout=5000)
    old = w.demos_panel.names()[0]
    w.demos_panel.rename_requested.emit(old, "pick cube")
    qtbot.waitUntil(lambda: w.demos_panel.names() == ["pick cube"], timeout=5000)
    w.demos_panel.rename_requested.emit("pick cube", "bad/name")
    qtbot.waitUntil(lambda: "not a usable name" in w.statusBar().currentMessage(), timeout=3000)
    assert w.demos_panel.names() == ["pick cube"]
    w.demos_panel.delete_requested.emit("pick cube")
    qtbot.waitUntil(lambda: w.demos_panel.names() == [], timeout=5000)
    qtbot.waitUntil(lambda: not w._can_play, timeout=3000)

    w.mapping_combo.setCurrentIndex(w.mapping_combo.findData("cartesian"))
    w.close()
    remembered = load_settings()
    assert remembered.source == "demo" and remembered.robot == "px100" and remembered.mapping == "cartesian"


def test_calibration_wizard_opens_on_the_live_feed(main_window, qtbot) -> None:
    w = main_window
    w.start_source("demo")
    w.calibrate_button.click()
    wizard = w.wizard
    assert wizard is not None
    qtbot.waitExposed(wizard)
    wizard.next()
    qtbot.waitUntil(lambda: wizard.capture_page.camera.frames_shown > 5, timeout=5000)
    wizard.reject()
    qtbot.waitUntil(lambda: w.wizard is None, timeout=2000)


def test_device_panel_switches_to_the_panda(main_window, qtbot) -> None:
    w = main_window
    panel = w.device_panel
    panel.disconnect_button.click()
    qtbot.waitUntil(lambda: panel.connect_button.isEnabled(), timeout=5000)
    panel.select(robot="panda")
    panel.connect_button.click()
    qtbot.waitUntil(lambda: w.device_worker.device is not None
                    and w.device_worker.device.profile.name == "panda", timeout=20000)
    qtbot.waitUntil(lambda: "panda_link0" in w.robot_view.link_names, timeout=10000)
    # the arm's meshes and its "connected" come as two signals from the device worker: the
    # panel may still say "connecting…" for a moment after the 3D view has the new arm
    qtbot.waitUntil(lambda: "Franka Panda" in panel.status_label.text(), timeout=5000)
    # the joint (Seed-B) mapping drives 4-joint arms only: the Panda gets the Cartesian one, and says so
    qtbot.waitUntil(lambda: w.mapping_combo.currentData() == "cartesian", timeout=10000)
    qtbot.waitUntil(lambda: w.mode_indicator.state.mapping == "cartesian", timeout=3000)


def test_mouse_orbits_the_3d_view_and_reset_restores_it(main_window, qtbot) -> None:
    from PySide6.QtTest import QTest

    view = main_window.robot_view
    start = dict(view.camera.opts)
    centre = QtCore.QPoint(view.width() // 2, view.height() // 2)
    QTest.mousePress(view, QtCore.Qt.MouseButton.LeftButton, QtCore.Qt.KeyboardModifier.NoModifier, centre)
    for dx in range(10, 110, 10):
        QTest.mouseMove(view, centre + QtCore.QPoint(dx, 0))
    QTest.mouseRelease(view, QtCore.Qt.MouseButton.LeftButton, QtCore.Qt.KeyboardModifier.NoModifier,
                       centre + QtCore.QPoint(100, 0))
    assert abs(view.camera.opts["azimuth"] - start["azimuth"]) > 20
    main_window.reset_view_button.click()
    assert view.camera.opts["azimuth"] == start["azimuth"] and view.camera.opts["distance"] == start["distance"]


def test_no_arm_backend_still_shows_the_commanded_arm(main_window, qtbot) -> None:
    w = main_window
    panel = w.device_panel
    panel.disconnect_button.click()
    qtbot.waitUntil(lambda: panel.connect_button.isEnabled(), timeout=5000)
    panel.select(backend="null")
    panel.connect_button.click()
    qtbot.waitUntil(lambda: w.device_worker.device is not None and w.device_worker.device.name == "NullDevice",
                    timeout=5000)
    drawn = w.robot_view.frames_drawn
    w.start_source("demo")
    qtbot.waitUntil(lambda: w._control.control_active, timeout=40000)   # arms on the act's fist
    # the links follow the joint state (forward kinematics), as they would for a real arm
    qtbot.waitUntil(lambda: w.robot_view.frames_drawn > drawn + 5, timeout=5000)
    assert panel.error_text == ""


def test_an_arm_connected_while_the_demo_hand_holds_the_pose_follows_it_within_seconds(qtbot) -> None:
    """A new arm waits for the activation pose to be taken afresh; the demo hand, already past
    its lead-in fist, begins its act again (fist, then the pose) rather than leave the arm still
    until the act's end, and a calibration prompt's hand is left where the prompt put it."""
    from handteach.gui.main_window import MainWindow
    from handteach.gui.settings import GuiSettings

    window = MainWindow(robot="px100", backend="sim", source="demo", connect=False, start_source=False,
                        settings=GuiSettings(source="demo"), remember=False)
    qtbot.addWidget(window)
    window.resize(1400, 860)
    window.show()
    try:
        window.start_source("demo")
        qtbot.waitUntil(lambda: window.tracking_worker is not None and window.tracking_worker.frames_tracked >= 60,
                        timeout=20000)      # two seconds of the act: past the lead-in, the pose held
        window.connect_device("sim", "px100")
        qtbot.waitUntil(lambda: window.device_worker.device is not None, timeout=20000)
        connected_s = time.monotonic()
        qtbot.waitUntil(lambda: window.arm_following, timeout=20000)
        # the act's lead-in is 1 s; its end, the next time it lets go, is ~15 s away
        assert time.monotonic() - connected_s < 6.0
        q_start = arm_q(window)
        qtbot.wait(1500)
        assert np.abs(arm_q(window) - q_start).max() > 0.02        # the arm moves with the hand
        # a prompt's hand is not restarted by the worker
        prompt = CalibrationPrompt(np.zeros(4), "at zero")
        assert window.tracking_worker.direct_demo_hand(prompt, window.device_worker.device.profile)
        assert not window.tracking_worker.restart_demo_act()
    finally:
        window.close()
        assert wait_threads_gone() == []
