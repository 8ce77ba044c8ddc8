"""The arm stays where STOP left it: a hand still in the activation pose does not take it back
(after Space, a new calibration, while the calibration wizard is open); Esc stops from a dialog;
a close keeps a recording whole; a replaced source's late error stops nothing."""

from __future__ import annotations

import time

import numpy as np
import pytest
from gui_helpers import arm_q
from PySide6 import QtCore, QtWidgets

pytest.importorskip("pytestqt")


def _start_driving(w, qtbot) -> None:
    """The demo hand takes the activation pose and drives the arm (it stays active for ~12 s)."""
    w.start_source("demo")
    qtbot.waitUntil(lambda: w._control.control_active, timeout=40000)   # arms on the act's fist


def _arm_motion_rad(w, qtbot, seconds: float) -> float:
    """How far the arm moves over a while (wall time: the GUI sim arm runs in real time)."""
    q0 = arm_q(w)
    moved = 0.0
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        qtbot.wait(50)
        moved = max(moved, float(np.max(np.abs(arm_q(w) - q0))))
    return moved


def test_space_keeps_the_arm_still_while_the_hand_stays_in_the_pose(main_window, qtbot) -> None:
    w = main_window
    _start_driving(w, qtbot)
    qtbot.waitUntil(lambda: w.device_worker.device.state().moving, timeout=5000)
    w.robot_view.setFocus()
    qtbot.keyClick(w.robot_view, QtCore.Qt.Key.Key_Space)
    # the next frames find the hand still in the pose: paused, not driving
    qtbot.waitUntil(lambda: w._control.paused and w._control.hand_found, timeout=3000)
    qtbot.waitUntil(lambda: not w.device_worker.device.state().moving, timeout=2000)
    assert _arm_motion_rad(w, qtbot, 1.0) < 0.01, "the hand took the arm back after STOP"
    assert w._control.hand_found and not w._control.control_active
    qtbot.waitUntil(lambda: w.mode_indicator.control.value == "PAUSED", timeout=2000)
    assert "fist" in w.mode_indicator.control.hint   # what re-arms it


def test_a_new_calibration_does_not_send_the_arm_after_the_hand(main_window, qtbot) -> None:
    w = main_window
    _start_driving(w, qtbot)
    w.control_worker.request_calibration.emit(None)   # rebuilds the live loop (defaults)
    qtbot.waitUntil(lambda: w._control.paused, timeout=3000)
    qtbot.waitUntil(lambda: not w.device_worker.device.state().moving, timeout=2000)
    assert _arm_motion_rad(w, qtbot, 1.0) < 0.01


def test_the_wizard_holds_the_arm_and_esc_there_stops(main_window, qtbot) -> None:
    w = main_window
    _start_driving(w, qtbot)
    w.calibrate_button.click()
    wizard = w.wizard
    assert wizard is not None
    qtbot.waitExposed(wizard)
    qtbot.waitUntil(lambda: w._control.suspended and not w._control.control_active, timeout=3000)
    qtbot.waitUntil(lambda: not w.device_worker.device.state().moving, timeout=2000)
    assert _arm_motion_rad(w, qtbot, 0.8) < 0.01, "the arm followed the hand during calibration"
    assert w.mode_indicator.control.value == "OFF"

    wizard.activateWindow()
    qtbot.waitUntil(wizard.isActiveWindow, timeout=3000)
    w._stopped_at = None
    qtbot.keyClick(wizard, QtCore.Qt.Key.Key_Escape)
    assert w._stopped_at is not None, "Esc in the wizard did not stop the arm"
    wizard.reject()
    qtbot.waitUntil(lambda: w.wizard is None and not w._control.suspended, timeout=3000)


@pytest.mark.parametrize("button", ["rename_button", "delete_button"])
def test_space_and_esc_in_the_rename_and_delete_dialogs_stop_the_arm(main_window, qtbot, tmp_path, button) -> None:
    from handteach.teach.store import DemoEntry

    w = main_window
    panel = w.demos_panel
    panel.set_entries([DemoEntry("pick", tmp_path / "pick.mcap", 10, 5, 1.0, "px100", None)], select="pick")
    renamed: list[object] = []
    deleted: list[object] = []
    panel.rename_requested.connect(lambda *a: renamed.append(a))
    panel.delete_requested.connect(lambda *a: deleted.append(a))
    seen: dict[str, object] = {}

    def press_keys() -> None:
        dialog = panel.active_dialog
        seen["dialog"] = dialog
        if dialog is None:
            return
        dialog.activateWindow()
        qtbot.waitUntil(dialog.isActiveWindow, timeout=3000)
        target = dialog.findChild(QtWidgets.QLineEdit) or dialog
        if isinstance(target, QtWidgets.QLineEdit):
            qtbot.keyClick(target, QtCore.Qt.Key.Key_End)   # the name comes selected: keep it
        w._stopped_at = None
        qtbot.keyClick(target, QtCore.Qt.Key.Key_Space)
        seen["space_stopped"] = w._stopped_at is not None
        if isinstance(target, QtWidgets.QLineEdit):
            seen["text"] = target.text()
        w._stopped_at = None
        qtbot.keyClick(target, QtCore.Qt.Key.Key_Escape)
        seen["esc_stopped"] = w._stopped_at is not None
        seen["closed"] = not dialog.isVisible()
        if dialog.isVisible():
            dialog.reject()

    QtCore.QTimer.singleShot(300, press_keys)
    getattr(panel, button).click()        # runs the modal dialog until press_keys closes it
    assert seen.get("dialog") is not None
    assert seen["esc_stopped"], "Esc in the dialog did not stop the arm"
    assert seen["closed"], "Esc did not close the dialog"
    if button == "rename_button":
        assert seen["text"] == "pick ", "a space typed into the name must stay text"
    else:
        assert seen["space_stopped"], "Space in the delete question did not stop the arm"
    assert renamed == [] and deleted == []


def test_closing_while_recording_keeps_the_file_whole(main_window, qtbot, monkeypatch) -> None:
    from mcap.writer import Writer

    from handteach.teach.store import read_demonstration

    finish = Writer.finish

    def slow_finish(self, *args, **kwargs):   # a slow disk: the summary lands half a second late
        time.sleep(0.5)
        return finish(self, *args, **kwargs)

    monkeypatch.setattr(Writer, "finish", slow_finish)
    w = main_window
    _start_driving(w, qtbot)
    w.press_key("r")
    qtbot.waitUntil(lambda: w._steps >= 15, timeout=10000)
    teach = w.control_worker.teach
    w.close()
    path = teach.last_path
    assert path is not None and path.is_file()
    demo = read_demonstration(path)
    assert not demo.recovered, "the file was cut short by the close"
    assert len(demo.steps) >= 15


def test_a_replaced_sources_late_error_stops_nothing(main_window, qtbot) -> None:
    w = main_window
    w.start_source("webcam:7")      # fails on its thread a moment later
    w.start_source("demo")          # replaced before its error arrives
    qtbot.waitUntil(lambda: w.camera_view.frames_shown > 10, timeout=10000)
    qtbot.wait(300)
    assert w.tracking_worker is not None and w.tracking_worker.running
    assert not w.banner.isVisible()


def test_a_working_source_clears_the_source_error_banner(main_window, qtbot) -> None:
    w = main_window
    w.start_source("webcam:7")
    qtbot.waitUntil(lambda: w.banner.isVisible() and w.tracking_worker is None, timeout=10000)
    w.start_source("demo")
    qtbot.waitUntil(lambda: not w.banner.isVisible(), timeout=10000)
    assert w.camera_view.frames_shown > 0


def test_disconnecting_while_the_hand_drives_reports_no_fault(main_window, qtbot) -> None:
    w = main_window
    messages: list[tuple[str, str]] = []
    w.control_worker.message.connect(lambda level, text: messages.append((level, text)))
    w.device_worker.message.connect(lambda level, text: messages.append((level, text)))
    _start_driving(w, qtbot)
    w.device_panel.disconnect_button.click()
    qtbot.waitUntil(lambda: w.device_worker.device is None and w.device_panel.connect_button.isEnabled(),
                    timeout=5000)
    qtbot.wait(300)
    assert [m for m in messages if m[0] == "error"] == []
    assert w.device_panel.error_text == ""


def test_the_status_line_keeps_the_connection_while_the_arm_reports(main_window, qtbot) -> None:
    panel = main_window.device_panel
    qtbot.waitUntil(lambda: "holding" in panel.status_label.text() or "moving" in panel.status_label.text(),
                    timeout=5000)
    assert "sim: PincherX-100" in panel.status_label.text(), "the line keeps what is connected"


def test_the_end_of_a_playback_leaves_the_arm_still_under_an_active_hand(main_window, qtbot) -> None:
    w = main_window
    _start_driving(w, qtbot)
    w.press_key("r")
    qtbot.waitUntil(lambda: w._steps >= 10, timeout=10000)
    w.press_key("r")
    qtbot.waitUntil(lambda: w._teach_state == "Idle" and w._can_play, timeout=5000)
    # the demo hand holds its first pose for 2 s: play from an arm at rest (still under the hand)
    qtbot.waitUntil(lambda: _arm_motion_rad(w, qtbot, 0.15) < 0.002 and w._control.control_active, timeout=8000)
    w.press_key("p")     # the hand stays in the pose while the arm replays
    qtbot.waitUntil(lambda: w._teach_state == "Playing", timeout=3000)
    qtbot.waitUntil(lambda: w._teach_state == "Idle", timeout=15000)
    assert w._control.hand_found
    qtbot.waitUntil(lambda: w._control.paused, timeout=3000)
    qtbot.waitUntil(lambda: not w.device_worker.device.state().moving, timeout=3000)
    assert _arm_motion_rad(w, qtbot, 0.8) < 0.01, "the hand snatched the arm at the playback's end"


def test_a_stopped_tracking_worker_feeds_nothing(qtbot) -> None:
    from handteach.gui.tracking_worker import TrackingWorker

    fed: list[float] = []
    worker = TrackingWorker("demo", sink=lambda _obs, t_s: fed.append(t_s))
    worker.start()
    qtbot.waitUntil(lambda: len(fed) > 5, timeout=10000)
    worker.stop()                  # returns without waiting for the thread
    qtbot.wait(100)                # a frame already past the check may still land
    count = len(fed)
    qtbot.wait(500)
    assert len(fed) == count, "a stopped source kept feeding the control loop"
    assert worker.join(5.0) and not worker.running


def test_a_hand_lost_for_a_moment_after_stop_does_not_take_the_arm_back(main_window, qtbot) -> None:
    w = main_window
    _start_driving(w, qtbot)
    w.stop()
    qtbot.waitUntil(lambda: w._control.paused, timeout=3000)
    # the tracker loses the hand now and then (no hand in a few frames), the hand stays in the pose
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.3:
        w.control_worker.submit_observation(None, time.monotonic())
        qtbot.wait(5)
    qtbot.waitUntil(lambda: w._control.paused and w._control.hand_found, timeout=3000)
    qtbot.waitUntil(lambda: not w.device_worker.device.state().moving, timeout=2000)
    assert _arm_motion_rad(w, qtbot, 1.0) < 0.01, "a lost frame undid STOP"
