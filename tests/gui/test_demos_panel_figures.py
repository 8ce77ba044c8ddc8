"""The demonstrations panel shows the selected recording's figures and speed plot; recordings
made in the window store the arm's measured state and the cube's poses."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")


def test_selected_demonstration_shows_figures_and_speed_plot(main_window, qtbot) -> None:
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.teach.demo_figures import compute_figures
    from handteach.teach.store import DemoLibrary

    w = main_window
    panel = w.demos_panel
    assert panel.figures is None and not panel.speed_plot.isVisible()
    w.start_source("demo")
    qtbot.waitUntil(lambda: w._control.control_active, timeout=40000)   # arms on the act's fist
    w.press_key("r")
    qtbot.waitUntil(lambda: w._steps >= 30, timeout=15000)
    w.press_key("r")
    qtbot.waitUntil(lambda: len(panel.names()) == 1, timeout=5000)
    qtbot.waitUntil(lambda: panel.figures is not None, timeout=5000)
    w.stop_source()
    shown = panel.figures
    assert shown.modality == "demo" and shown.steps >= 30
    assert "demo," in panel.figures_label.text() and "path" in panel.figures_label.text()
    assert panel.speed_plot.isVisible()
    x, y = panel._speed_curve.getData()
    assert len(x) > 5 and np.nanmax(y) > 0.0

    demo = DemoLibrary(w.control_worker._library.folder).load(panel.names()[0])
    assert demo.info.scene == "seed_b"
    assert all(s.measured_q_rad is not None for s in demo.steps)
    assert all("cube" in s.objects for s in demo.steps)
    again = compute_figures(panel.names()[0], demo, RobotModel(load_profile("px100")), load_scene("seed_b"))
    assert again.path_length_m == pytest.approx(shown.path_length_m)
    assert again.duration_s == pytest.approx(shown.duration_s)

    panel.delete_requested.emit(panel.names()[0])
    qtbot.waitUntil(lambda: panel.figures is None, timeout=5000)
    assert not panel.speed_plot.isVisible()
