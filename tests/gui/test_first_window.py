"""The main window opens under Xvfb and renders the simulated PX100 in its scene."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from handteach.gui.main_window import MainWindow  # noqa: E402
from handteach.robot.profile import load_profile  # noqa: E402


def _rgb(image) -> np.ndarray:
    from PySide6 import QtGui

    image = image.convertToFormat(QtGui.QImage.Format.Format_RGB888)
    buffer = np.frombuffer(image.constBits(), dtype=np.uint8)
    # rows may be padded to 4 bytes
    return buffer.reshape(image.height(), image.bytesPerLine())[:, : image.width() * 3].reshape(
        image.height(), image.width(), 3).copy()


def test_first_window_renders_the_arm_at_home(qtbot) -> None:
    window = MainWindow(robot="px100")
    qtbot.addWidget(window)
    window.resize(900, 600)
    window.show()
    qtbot.waitExposed(window)
    latest = {}
    window.device_worker.snapshot.connect(lambda s: latest.__setitem__("s", s))
    home = load_profile("px100").home_rad
    # the arm starts at its sleep pose and is sent home once connected
    qtbot.waitUntil(lambda: "s" in latest and np.max(np.abs(latest["s"].state.q_rad - home)) < 2e-2,
                    timeout=15000)
    assert set(window.robot_view.link_names) >= {"base_link", "upper_arm_link", "forearm_link", "gripper_link"}
    qtbot.wait(200)  # let the view draw the last poses
    with_arm = _rgb(window.grab_window())
    assert with_arm.std() > 10, "the window is blank"

    # the same view without the arm: the arm's pixels are what differs
    view = window.robot_view
    view.set_arm_visible(False)
    qtbot.wait(100)
    without_arm = _rgb(window.grab_window())
    # compare the 3D pane only: the panels beside it update their live figures meanwhile
    top_left = view.mapTo(window, view.rect().topLeft())
    y0, x0 = top_left.y(), top_left.x()
    pane = (slice(y0, y0 + view.height()), slice(x0, x0 + view.width()))
    assert with_arm[pane].std() > 10, "the 3D pane is blank"
    changed = np.any(np.abs(with_arm[pane].astype(int) - without_arm[pane].astype(int)) > 30, axis=2)
    assert changed.sum() > 2000, "the arm is not drawn"
    window.close()
    assert not window.device_worker._thread.isRunning()
    assert not window.control_worker._thread.isRunning()
