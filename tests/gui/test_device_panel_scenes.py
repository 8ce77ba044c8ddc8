"""The device panel's scene choice: the scenes that fit the chosen arm, the simulated arm
reconnected in the one chosen, and the choice remembered per arm between runs."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from gui_helpers import live_worker_threads, wait_threads_gone

from handteach.robot.profile import load_profile
from handteach.robot.scene import scenes_for_robot

pytest.importorskip("pytestqt")


def _catalog(*robots: str) -> dict[str, list[tuple[str, str]]]:
    return {robot: [(name, scene.description)
                    for name, scene in scenes_for_robot(robot, load_profile(robot).default_scene).items()]
            for robot in robots}


def _choose(combo, name: str) -> None:
    """As the operator does: pick the entry (activated, not just a changed index)."""
    index = combo.findData(name)
    assert index >= 0, f"{name} is not offered"
    combo.setCurrentIndex(index)
    combo.activated.emit(index)


def test_the_panel_offers_each_arm_its_scenes_and_says_which_one_is_chosen(qtbot) -> None:
    from handteach.gui.device_panel import DevicePanel

    panel = DevicePanel()
    qtbot.addWidget(panel)
    catalog = _catalog("px100", "panda")
    panel.set_scene_catalog(catalog)
    for robot in ("px100", "panda"):
        panel.select(backend="sim", robot=robot)
        assert panel.scene_names() == [name for name, _ in catalog[robot]]
        assert panel.scene == load_profile(robot).default_scene, "an arm starts in its default scene"
        assert panel.scene_combo.isEnabled()
    other = panel.scene_names()[1]
    with qtbot.waitSignal(panel.scene_chosen, timeout=1000) as chosen:
        _choose(panel.scene_combo, other)
    assert chosen.args == ["panda", other]
    # the choice stays with its arm: the PX100 keeps its own, the Panda shows its choice again
    panel.select(robot="px100")
    assert panel.scene == load_profile("px100").default_scene
    panel.select(robot="panda")
    assert panel.scene == other
    # only the simulator has a scene to choose
    panel.select(backend="null")
    assert not panel.scene_combo.isEnabled()


@pytest.fixture
def panda_window(qtbot) -> Iterator[object]:
    """Opens windows on the simulated Panda (settings from the test's own config folder);
    every one is closed and checked for leftover threads afterwards."""
    from handteach.gui.main_window import MainWindow

    assert not live_worker_threads(), f"threads left by an earlier test: {live_worker_threads()}"
    windows: list[MainWindow] = []

    def open_window(**options: object) -> MainWindow:
        window = MainWindow(source="demo", connect=True, start_source=False, **options)  # type: ignore[arg-type]
        qtbot.addWidget(window)
        window.show()
        qtbot.waitExposed(window)
        qtbot.waitUntil(lambda: window.device_worker.device is not None
                        and window.control_worker.teach is not None
                        and window.control_worker.teach.player is not None, timeout=20000)
        qtbot.waitUntil(lambda: window.device_panel.scene_names() != [], timeout=5000)
        windows.append(window)
        return window

    yield open_window
    for window in windows:
        window.close()
        assert not window.device_worker._thread.isRunning()
        assert not window.control_worker._thread.isRunning()
    assert wait_threads_gone() == []


def test_a_chosen_scene_reconnects_the_sim_arm_there_and_is_remembered(panda_window, qtbot) -> None:
    from handteach.gui.settings import load_settings

    panda = load_profile("panda")
    w = panda_window(robot="panda", backend="sim")
    panel = w.device_panel
    offered = [name for name, _ in _catalog("panda")["panda"]]
    assert panel.scene_names() == offered
    assert w.device_worker.device.scene_name == panda.default_scene == panel.scene
    other = next(name for name in offered if name != panda.default_scene)
    first_device = w.device_worker.device

    _choose(panel.scene_combo, other)
    qtbot.waitUntil(lambda: w.device_worker.device is not None and w.device_worker.device is not first_device
                    and w.device_worker.device.connected, timeout=20000)
    assert w.device_worker.device.scene_name == other
    # the control loop drives the new arm, and the panel is ready for the next choice
    qtbot.waitUntil(lambda: w.control_worker._device is w.device_worker.device, timeout=10000)
    qtbot.waitUntil(panel.scene_combo.isEnabled, timeout=5000)
    assert panel.scene == other and panel.disconnect_button.isEnabled()
    w.close()
    assert load_settings().scenes == {"panda": other}

    # the next run opens the Panda in the scene chosen last
    again = panda_window()
    assert again.robot_name == "panda"
    assert again.device_worker.device.scene_name == other == again.device_panel.scene
    # back to the arm's default: nothing pinned, the default follows the arm's profile
    device = again.device_worker.device
    _choose(again.device_panel.scene_combo, panda.default_scene)
    qtbot.waitUntil(lambda: again.device_worker.device is not None and again.device_worker.device is not device
                    and again.device_worker.device.connected, timeout=20000)
    assert again.device_worker.device.scene_name == panda.default_scene
    again.close()
    assert "panda" not in load_settings().scenes
