"""With no camera, the demo hand follows the calibration wizard: it goes to each prompted place
and holds still, so a person clicking Next runs the wizard to a saved profile, on either arm."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PySide6 import QtCore, QtWidgets

from handteach.gui.calibration_wizard import CalibrationWizard
from handteach.gui.tracking_worker import TrackingWorker
from handteach.mapping.calibration import calibrations_dir, load_profile_named

pytest.importorskip("pytestqt")

CAPTURE_TIMEOUT_MS = 40000   # 7 places, each about 1 s of moving and 1 s of holding


def _click(wizard: QtWidgets.QWizard, which: QtWidgets.QWizard.WizardButton) -> None:
    button = wizard.button(which)
    assert button.isVisible() and button.isEnabled(), f"{which} cannot be clicked on {wizard.currentPage().title()}"
    button.click()


def _run_to_the_end(wiz: CalibrationWizard, qtbot, name: str) -> object:
    Next = QtWidgets.QWizard.WizardButton.NextButton
    _click(wiz, Next)
    assert wiz.currentPage() is wiz.capture_page
    qtbot.waitUntil(wiz.capture_page.isComplete, timeout=CAPTURE_TIMEOUT_MS)
    # no capture was refused on the way: the hand went where each prompt asked
    assert "where point" not in wiz.capture_page.message_label.text()
    _click(wiz, Next)
    qtbot.waitUntil(lambda: not wiz.fit_page.fitting, timeout=10000)
    assert wiz.shared.result is not None, wiz.fit_page.error_label.text()
    table = wiz.fit_page.table
    assert table.rowCount() == len(wiz.shared.prompts)
    # the residuals shown are the fit's: small for a hand that held still where it was asked
    # (in real time a busy machine delivers frames unevenly: a little of each move can be in
    # the held second; the headless run on script time is held to a few px)
    joint_rows = [r for r in range(table.rowCount()) if table.item(r, 1).text() != "–"]
    assert len(joint_rows) == 7       # then the 7 hand-space rows: their Cartesian residual only
    px = [float(table.item(r, 1).text()) for r in joint_rows]
    mm = [float(table.item(r, 2).text()) for r in range(table.rowCount())]
    assert max(px) < 8.0 and max(mm) < 60.0, (px, mm)
    assert "Cartesian (hand space, 7 points)" in wiz.fit_page.cartesian_label.text()
    names = [table.horizontalHeaderItem(c).text() for c in range(3, 6)]
    assert all(n.endswith("[rad]") for n in names)
    assert "worst" in wiz.fit_page.overall_label.text()
    _click(wiz, Next)
    assert wiz.currentPage() is wiz.live_page
    # the demo hand acts again: the ghost follows it through the new mapping, within the limits
    qtbot.waitUntil(lambda: wiz.live_page.last_ghost_q is not None, timeout=10000)
    first = wiz.live_page.last_ghost_q.copy()
    qtbot.waitUntil(lambda: np.max(np.abs(wiz.live_page.last_ghost_q - first)) > 0.05, timeout=10000)
    profile = wiz.shared.profile
    assert np.all(wiz.live_page.last_ghost_q >= profile.lower_rad - 1e-9)
    assert np.all(wiz.live_page.last_ghost_q <= profile.upper_rad + 1e-9)
    _click(wiz, Next)
    wiz.save_page.name_edit.setText(name)
    with qtbot.waitSignal(wiz.calibrated, timeout=5000) as signal:
        _click(wiz, QtWidgets.QWizard.WizardButton.FinishButton)
    return signal.args[0]


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_a_first_run_without_a_camera_from_guide_to_loop(qtbot, robot: str) -> None:
    """The window on a fresh machine with the demo hand: guide → calibration → record → replay → loop."""
    from gui_helpers import arm_q, wait_threads_gone

    from handteach.gui.main_window import MainWindow

    window = MainWindow(robot=robot, backend="sim", source="demo", connect=True, start_source=True)
    qtbot.addWidget(window)
    window.resize(1500, 900)
    window.show()
    qtbot.waitExposed(window)
    window.activateWindow()
    qtbot.waitUntil(window.isActiveWindow, timeout=3000)
    try:
        assert window.guide.isVisible()
        qtbot.waitUntil(lambda: window.device_worker.device is not None and window.control_worker.teach is not None
                        and window.control_worker.teach.player is not None, timeout=30000)
        window.open_calibration()
        wiz = window.wizard
        assert isinstance(wiz, CalibrationWizard)
        saved = _run_to_the_end(wiz, qtbot, f"demo {robot}")
        raw = json.loads((calibrations_dir() / f"demo {robot}.json").read_text())
        # 7 joint prompts and 7 hand-space prompts; the demo hand's hand space gives a Cartesian fit
        assert raw["robot"] == robot and len(raw["points"]) == 14
        assert raw["workspace"] is not None and raw["cartesian_rms_m"] < 0.005
        assert load_profile_named(f"demo {robot}").seed_b == saved.seed_b
        # the window takes the new calibration into use, and the demo hand acts again
        qtbot.waitUntil(lambda: f"demo {robot}" in window.calibration_label.text(), timeout=5000)
        assert window.wizard is None

        # record by the button, while the demo hand drives the arm
        qtbot.waitUntil(lambda: window._control.control_active, timeout=20000)
        window.teach_controls.record_button.click()
        qtbot.waitUntil(lambda: window._teach_state == "Recording", timeout=5000)
        assert not window.guide.isVisible(), "the guide is gone after the first recording"
        # long enough that the arm moved while recording (the Panda's act starts slowly), so its
        # replay moves the arm too
        q_at_record = arm_q(window)
        qtbot.waitUntil(lambda: window._steps >= 20 and float(np.max(np.abs(arm_q(window) - q_at_record))) > 0.2,
                        timeout=30000)
        window.teach_controls.record_button.click()
        qtbot.waitUntil(lambda: window._teach_state == "Idle" and window._can_play, timeout=10000)

        # replay with P, loop with L: the arm moves through the recording, within its limits
        window.stop_source()
        qtbot.wait(200)
        q_before = arm_q(window)
        qtbot.keyClick(window.robot_view, QtCore.Qt.Key.Key_L)
        qtbot.waitUntil(lambda: window._loop, timeout=3000)
        qtbot.keyClick(window.robot_view, QtCore.Qt.Key.Key_P)
        qtbot.waitUntil(lambda: window._teach_state == "Playing", timeout=5000)
        profile = window.device_worker.device.profile
        moved = []

        def moving_inside_limits() -> bool:
            q = arm_q(window)
            assert np.all(q >= profile.lower_rad - 1e-3) and np.all(q <= profile.upper_rad + 1e-3)
            moved.append(float(np.max(np.abs(q - q_before))))
            return moved[-1] > 0.05

        qtbot.waitUntil(moving_inside_limits, timeout=20000)
        window.stop()
        qtbot.waitUntil(lambda: window._teach_state == "Idle", timeout=5000)
        assert window.teach_controls.play_button.isEnabled()
    finally:
        window.close()
    assert window.tracking_worker is None
    assert wait_threads_gone() == []


def test_demo_hand_calibrates_the_panda_chosen_in_the_wizard(qtbot) -> None:
    worker = TrackingWorker("demo")
    wiz = CalibrationWizard("px100", "demo", feed=worker)
    qtbot.addWidget(wiz)
    wiz.show()
    qtbot.waitExposed(wiz)
    worker.start()
    try:
        combo = wiz.setup_page.robot_combo
        combo.setCurrentIndex(combo.findData("panda"))
        saved = _run_to_the_end(wiz, qtbot, "demo panda")
        assert saved.robot == "panda"
        profile = load_profile_named("demo panda")
        assert profile.robot == "panda" and len(profile.points) == 14 and profile.workspace is not None
    finally:
        worker.join()
        wiz.close()
