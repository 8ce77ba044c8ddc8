"""The window over ROS: connect from the device panel, the master's loss on the ARM tile, reconnect."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("pytestqt")

from PySide6 import QtCore  # noqa: E402

# as the application does: GL views in several windows share their GL resources
QtCore.QCoreApplication.setAttribute(QtCore.Qt.ApplicationAttribute.AA_ShareOpenGLContexts)

from ros_helpers import start_master, start_ros_sim  # noqa: E402

pytestmark = pytest.mark.timeout(180)


def test_master_loss_shows_on_the_arm_tile_and_a_new_master_connects(ros_master, ros_sim_factory, qtbot,
                                                                     tmp_path: Path) -> None:
    from handteach.gui.main_window import MainWindow

    ros_sim_factory("px100")
    w = MainWindow(robot="px100", backend="ros", source="demo", connect=False, start_source=False,
                   remember=False, ros_master=ros_master.uri)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    panel = w.device_panel
    assert panel.ros_master_edit.isEnabled() and panel.ros_master_edit.text() == ros_master.uri
    qtbot.mouseClick(panel.connect_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.device_worker.device is not None and w.device_worker.device.connected, timeout=20000)
    qtbot.waitUntil(lambda: w.mode_indicator.device.value in ("CONNECTED", "MOVING"), timeout=5000)
    qtbot.waitUntil(lambda: panel.latency_label.text().endswith(" ms"), timeout=10000)   # the home move's call

    ros_master.kill()
    qtbot.waitUntil(lambda: w.mode_indicator.device.value == "ERROR", timeout=5000)
    assert w.mode_indicator.device.hint == "ROS master lost"
    assert f"lost the ROS master at {ros_master.uri}" in panel.error_text
    qtbot.waitUntil(lambda: w.device_worker.device is None, timeout=5000)
    # usable: the operator can connect again (the panel hears of the loss by a queued signal,
    # a moment after the device worker lets the arm go)
    qtbot.waitUntil(panel.connect_button.isEnabled, timeout=5000)

    master2 = start_master(tmp_path)
    sim2 = start_ros_sim(master2, "px100")
    try:
        panel.ros_master_edit.setText(master2.uri)
        qtbot.mouseClick(panel.connect_button, QtCore.Qt.MouseButton.LeftButton)
        qtbot.waitUntil(lambda: w.device_worker.device is not None and w.device_worker.device.connected,
                        timeout=20000)
        qtbot.waitUntil(lambda: w.mode_indicator.device.value in ("CONNECTED", "MOVING"), timeout=5000)
        assert w.device_worker.device.settings.master_uri == master2.uri
        w.close()
    finally:
        sim2.stop()
        master2.stop()


def test_a_killed_driver_shows_on_the_arm_tile_and_a_new_one_connects(ros_master, ros_sim_factory, qtbot) -> None:
    import os
    import signal
    import time

    from ros_helpers import publisher_pids

    from handteach.gui.main_window import MainWindow

    ros_sim_factory("px100")
    # the demo hand drives the arm: the driver dies during live control
    w = MainWindow(robot="px100", backend="ros", source="demo", connect=False, start_source=True,
                   remember=False, ros_master=ros_master.uri)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    panel = w.device_panel
    qtbot.mouseClick(panel.connect_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.device_worker.device is not None and w.device_worker.device.connected, timeout=20000)
    qtbot.waitUntil(lambda: w.mode_indicator.device.value in ("CONNECTED", "MOVING"), timeout=5000)
    device = w.device_worker.device
    (pid,) = publisher_pids(ros_master, device.settings.topics["joint_states"])
    os.kill(pid, signal.SIGKILL)
    killed_s = time.monotonic()
    qtbot.waitUntil(lambda: w.mode_indicator.device.value == "ERROR", timeout=5000)
    shown_s = time.monotonic() - killed_s
    assert w.mode_indicator.device.hint == "arm driver lost"
    assert "lost the arm's driver" in panel.error_text and "/px100/joint_states" in panel.error_text
    assert shown_s < 1.5, f"the window showed the loss {shown_s:.2f} s after the driver died"
    qtbot.waitUntil(panel.connect_button.isEnabled, timeout=5000)
    # a driver started again: the operator connects from the same window
    ros_sim_factory("px100")
    qtbot.mouseClick(panel.connect_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.device_worker.device is not None and w.device_worker.device.connected, timeout=20000)
    qtbot.waitUntil(lambda: w.mode_indicator.device.value in ("CONNECTED", "MOVING"), timeout=5000)
    w.close()
