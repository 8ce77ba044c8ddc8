"""The generation panel: from the selected demonstration, episodes generated in the simulator
while the window stays responsive; the kept ones are whole recordings in the library's
generated folder, and the panel shows the progress and the result."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

pytest.importorskip("pytestqt")


def test_the_window_generates_episodes_from_the_selected_demonstration(main_window, qtbot) -> None:
    from PySide6 import QtCore

    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.runs.validation import record_demonstration
    from handteach.teach.store import read_demonstration

    w = main_window
    folder = Path(w.control_worker._library.folder)
    record_demonstration(load_profile("px100"), load_scene("seed_b"), folder, stem="taught")
    w.demos_panel.refresh_requested.emit()
    qtbot.waitUntil(lambda: "taught" in w.demos_panel.names(), timeout=5000)
    w.demos_panel.list.setCurrentRow(w.demos_panel.names().index("taught"))
    panel = w.generation_panel
    qtbot.waitUntil(panel.start_button.isEnabled, timeout=3000)
    panel.count_spin.setValue(2)
    panel.noise_spin.setValue(4.0)
    panel.yaw_spin.setValue(30.0)
    # the GUI thread keeps turning while the simulators work
    ticks: list[float] = []
    timer = QtCore.QTimer()
    timer.timeout.connect(lambda: ticks.append(time.monotonic()))
    timer.start(50)
    qtbot.mouseClick(panel.start_button, QtCore.Qt.MouseButton.LeftButton)
    assert panel.stop_button.isEnabled() and not panel.start_button.isEnabled()
    qtbot.waitUntil(lambda: panel.status_label.text().startswith("done"), timeout=180000)
    timer.stop()
    assert panel.progress_bar.value() == 2 and panel.progress_bar.maximum() == 2
    assert "2 of 2 kept" in panel.status_label.text()
    gaps = [b - a for a, b in zip(ticks, ticks[1:], strict=False)]
    assert len(ticks) > 20 and max(gaps) < 1.0, f"the GUI thread stalled {max(gaps):.2f} s"
    out = panel.out_folder
    assert out is not None and out.parent == folder / "generated"
    episodes = sorted(out.glob("gen-*.mcap"))
    assert len(episodes) == 2
    for path in episodes:
        demo = read_demonstration(path)
        assert not demo.recovered and demo.info.provenance["source"] == "taught"
    assert panel.start_button.isEnabled() and not panel.stop_button.isEnabled()
