"""The program panel in the window: a program run by the demo hand's gestures (both branches),
the current step lit and what a wait waits for, live control off while it runs, and STOP (Space,
the button) while waiting and while playing."""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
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


@dataclass
class WaitSeen:
    """What the window showed when a wait began, taken right after the window's own slot handled
    the event (on a loaded machine the demo hand's gesture and the rest of the run can come before
    a test looks at the window)."""

    status: str
    lit: str
    running: bool
    owned: bool
    live_allowed: bool


class _WaitWatcher(QtCore.QObject):
    """Lives on the GUI thread: its slot is queued after the window's (connected earlier) for
    each event, so it sees the panel as that event left it."""

    def __init__(self, window) -> None:
        super().__init__()
        self.window = window
        self.seen: list[WaitSeen] = []
        window.program_worker.event.connect(self.on_event)

    @QtCore.Slot(object)
    def on_event(self, event: ProgramEvent) -> None:
        if event.kind != "waiting":
            return
        panel, device = self.window.program_panel, self.window.device_worker.device
        with device.arm_control.commanding("live") as allowed:
            live_allowed = bool(allowed)
        self.seen.append(WaitSeen(panel.status.text(), panel.lit_text(), panel.running,
                                  device.arm_control.owner is not None, live_allowed))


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
    watcher = _WaitWatcher(w)
    waits = watcher.seen
    for runs, (gesture, demo) in enumerate((("thumbs_up", "to_A"), ("victory", "to_B")), 1):
        events.clear()
        waits.clear()
        w.demo_gestures = [gesture]
        assert w.run_program(panel.editor.toPlainText())
        qtbot.waitUntil(lambda: bool(waits), timeout=20000)
        # the wait said what it waits for; the choose was lit; live control was off (the program held the arm)
        wait = waits[0]
        assert "waiting for thumbs_up or victory (at most 30 s)" in wait.status, wait
        assert wait.lit.strip().endswith("choose 30") and wait.running, wait
        assert wait.owned and not wait.live_allowed, wait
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
    # the event list fills on the worker's thread; the panel shows the event once the window's
    # queued slot has run
    qtbot.waitUntil(lambda: "waiting for thumbs_down" in panel.status.text(), timeout=5000)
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
