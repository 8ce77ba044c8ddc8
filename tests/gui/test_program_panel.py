"""The program panel in the window: a program run by the demo hand's gestures (both branches),
the current step lit and what a wait waits for, live control off while it runs, and STOP (Space,
the button) while waiting and while playing."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PySide6 import QtCore  # noqa: E402

from handteach.teach.program import ProgramEvent  # noqa: E402


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, tuple[float, float]]]:
    from handteach.runs.programs import teach_two_destinations

    folder = tmp_path_factory.mktemp("taught")
    return folder, teach_two_destinations(folder)


def _into_library(window, taught) -> dict[str, tuple[float, float]]:
    from handteach.teach.store import DemoLibrary

    folder, destinations = taught
    library = DemoLibrary()
    library.folder.mkdir(parents=True, exist_ok=True)
    for name in ("to_A", "to_B"):
        shutil.copy(folder / f"{name}.mcap", library.folder / f"{name}.mcap")
    window.control_worker.request_refresh.emit()
    return destinations


def _events(window) -> list[ProgramEvent]:
    events: list[ProgramEvent] = []
    window.program_worker.event.connect(events.append)
    return events


def _finished(window, qtbot, runs: int, timeout_ms: int) -> str:
    qtbot.waitUntil(lambda: window.program_panel.log_list.count() >= runs and not window.program_worker.running,
                    timeout=timeout_ms)
    return window.program_panel.log_list.item(0).text()


def test_a_program_run_by_the_demo_hand_takes_both_branches(main_window, qtbot, taught) -> None:
    from handteach.runs.programs import TWO_BRANCH_PROGRAM

    w = main_window
    destinations = _into_library(w, taught)
    qtbot.waitUntil(lambda: set(w.program_panel.demo_names) >= {"to_A", "to_B"}, timeout=10000)
    w.start_source("demo")
    qtbot.waitUntil(lambda: w.tracking_worker is not None, timeout=10000)
    panel = w.program_panel
    panel.set_text(TWO_BRANCH_PROGRAM)
    assert panel.steps_list.count() == 7 and "problem" not in panel.status.text()
    device = w.device_worker.device
    cube_home = device.object_pose("cube")[0].copy()
    events = _events(w)
    for runs, (gesture, demo) in enumerate((("thumbs_up", "to_A"), ("victory", "to_B")), 1):
        events.clear()
        w.demo_gestures = [gesture]
        assert w.run_program(panel.editor.toPlainText())
        qtbot.waitUntil(lambda: any(e.kind == "waiting" for e in events), timeout=20000)
        # the wait says what it waits for; the choose is lit; live control is off (the program holds the arm)
        assert "waiting for thumbs_up or victory (at most 30 s)" in panel.status.text()
        assert panel.lit_text().strip().endswith("choose 30") and panel.running
        assert device.arm_control.owner is not None
        with device.arm_control.commanding("live") as allowed:
            assert not allowed
        text = _finished(w, qtbot, runs, 120000)
        assert text.startswith(f"done: line 5 → {gesture}"), text
        assert any(e.kind == "step" and e.text == f"play {demo}" for e in events)
        cube = device.object_pose("cube")[0]
        xy = destinations[demo]
        assert np.hypot(cube[0] - xy[0], cube[1] - xy[1]) < 0.01, (demo, cube)
        assert device.arm_control.owner is None and not panel.running
        device.reset_object("cube", cube_home, 0.722740)      # the next part on the platform
        time.sleep(0.3)


def test_stop_ends_a_program_while_waiting_and_while_playing(main_window, qtbot, taught) -> None:
    w = main_window
    _into_library(w, taught)
    qtbot.waitUntil(lambda: "to_A" in w.program_panel.demo_names, timeout=10000)
    panel = w.program_panel
    events = _events(w)
    # while waiting (the hand shows nothing it waits for): Space
    panel.set_text('steps = [\n    "wait gesture thumbs_down",\n]\n')
    assert w.run_program(panel.editor.toPlainText())
    qtbot.waitUntil(lambda: any(e.kind == "waiting" for e in events), timeout=20000)
    assert "waiting for thumbs_down" in panel.status.text()
    w.activateWindow()      # the window's shortcuts need it active (no window manager under Xvfb)
    qtbot.waitUntil(w.isActiveWindow, timeout=3000)
    qtbot.keyClick(w, QtCore.Qt.Key.Key_Space)
    assert _finished(w, qtbot, 1, 15000).startswith("stopped")
    # while playing: the STOP button; the arm holds where it was
    events.clear()
    panel.set_text('adapt = true\nsteps = [\n    "play to_A",\n    "home",\n]\n')
    assert w.run_program(panel.editor.toPlainText())
    qtbot.waitUntil(lambda: any(e.kind == "replay" for e in events), timeout=20000)
    qtbot.wait(2500)
    qtbot.mouseClick(w.stop_button, QtCore.Qt.MouseButton.LeftButton)
    assert _finished(w, qtbot, 2, 15000).startswith("stopped")
    assert not any(e.kind == "step" and e.text == "home" for e in events)
    device = w.device_worker.device
    q_stop = np.asarray(device.state().q_rad).copy()
    qtbot.wait(600)
    assert float(np.max(np.abs(np.asarray(device.state().q_rad) - q_stop))) < 0.03
