"""The first-run guide: shown on a fresh start over the camera pane, it lights the steps the
demo hand acts out, never takes the keys, and is gone after the first recording (also at the
next start); the Help menu shows it again, lists the shortcuts and opens the data folder."""

from __future__ import annotations

from pathlib import Path

import pytest
from PySide6 import QtCore, QtGui, QtWidgets

from handteach.gui.help_menu import SHORTCUTS
from handteach.gui.settings import load_settings
from handteach.paths import user_data_path

pytest.importorskip("pytestqt")


def test_the_guide_leads_to_a_first_recording_and_then_stays_away(main_window, qtbot) -> None:
    w = main_window
    assert w.guide.isVisible(), "a fresh start shows the guide"
    assert w.help_menu.guide_action.isChecked()
    # it sits on the camera pane and takes no click
    assert w.guide.parentWidget() is w.camera_view
    assert w.guide.testAttribute(QtCore.Qt.WidgetAttribute.WA_TransparentForMouseEvents)
    assert w.camera_view.rect().contains(w.guide.geometry())
    w.start_source("demo")
    qtbot.waitUntil(lambda: "demo hand" in w.guide.title.text(), timeout=5000)
    # the demo hand raises its fingers and pinches in its act: the guide lights those steps
    seen: set[str] = set()
    qtbot.waitUntil(lambda: seen.add(w.guide.lit or "") or {"pose", "pinch"} <= seen, timeout=30000)

    # the keys go through the guide: R starts recording, and the guide goes
    qtbot.keyClick(w.camera_view, QtCore.Qt.Key.Key_R)
    qtbot.waitUntil(lambda: w.control_worker.teach.state.value == "recording", timeout=5000)
    qtbot.waitUntil(lambda: not w.guide.isVisible(), timeout=3000)
    assert not w.help_menu.guide_action.isChecked()
    qtbot.wait(1500)
    qtbot.keyClick(w.camera_view, QtCore.Qt.Key.Key_R)
    qtbot.waitUntil(lambda: w.control_worker.teach.state.value == "idle", timeout=10000)
    assert not w.guide.isVisible()

    # the Help menu brings it back, and hides it again
    w.help_menu.guide_action.trigger()
    assert w.guide.isVisible()
    w.help_menu.guide_action.trigger()
    assert not w.guide.isVisible()
    w.shutdown()
    assert load_settings().guide_done, "the next start shows no guide"


def test_help_lists_the_shortcuts_and_opens_the_data_folder(main_window, qtbot, monkeypatch) -> None:
    w = main_window
    titles = [a.text() for a in w.help_menu.menu.actions()]
    assert any("guide" in t for t in titles) and any("shortcuts" in t for t in titles)
    w.help_menu.shortcuts_action.trigger()
    box = w.help_menu.shortcuts_dialog
    assert box is not None and box.isVisible() and not box.isModal()
    doc = QtGui.QTextDocument()
    doc.setHtml(box.text())
    for key, _what in SHORTCUTS:
        assert key in doc.toPlainText()
    box.close()

    # the desktop's file manager cannot exist here: the URL it would be given is what is checked
    opened: list[QtCore.QUrl] = []
    monkeypatch.setattr(QtGui.QDesktopServices, "openUrl", lambda url: opened.append(url) or True)
    assert not user_data_path().exists() or user_data_path().is_dir()
    w.help_menu.folder_action.trigger()
    qtbot.waitUntil(lambda: bool(opened), timeout=5000)
    folder = Path(opened[0].toLocalFile())
    assert folder == user_data_path() and folder.is_dir()
    assert str(folder) in w.statusBar().currentMessage()


def test_a_window_after_the_first_recording_starts_without_the_guide(qtbot) -> None:
    from handteach.gui.main_window import MainWindow
    from handteach.gui.settings import save_settings

    settings = load_settings()
    settings.guide_done = True
    save_settings(settings)
    window = MainWindow(robot="px100", backend="null", source="demo", connect=False)
    qtbot.addWidget(window)
    window.show()
    qtbot.waitExposed(window)
    try:
        assert not window.guide.isVisible()
        assert not window.help_menu.guide_action.isChecked()
    finally:
        window.close()
    for widget in QtWidgets.QApplication.topLevelWidgets():
        assert not (widget.isVisible() and widget is window)
