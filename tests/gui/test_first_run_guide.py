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


def _count_rgb(image: QtGui.QImage, rect: QtCore.QRect, rgb: tuple[int, int, int], tolerance: int = 40) -> int:
    found = 0
    for y in range(rect.top(), rect.bottom(), 2):
        for x in range(rect.left(), rect.right(), 2):
            c = image.pixelColor(x, y)
            found += abs(c.red() - rgb[0]) + abs(c.green() - rgb[1]) + abs(c.blue() - rgb[2]) < tolerance
    return found


def test_the_guide_shows_its_text_and_the_lit_step_as_it_changes(qtbot) -> None:
    """The guide is drawn from a picture made when its text changes: what the pane shows must
    follow each change (the lit step, a narrower pane that wraps the text onto more lines)."""
    from types import SimpleNamespace

    from handteach.gui.first_run_guide import FirstRunGuide

    pane = QtWidgets.QWidget()
    pane.setStyleSheet("background: black;")
    pane.setAutoFillBackground(True)
    pane.resize(640, 400)
    guide = FirstRunGuide(pane)
    qtbot.addWidget(pane)
    pane.show()
    qtbot.waitExposed(pane)
    lit_green = (0x2E, 0x9E, 0x4F)

    def shown() -> QtGui.QImage:
        return pane.grab().toImage()

    idle = shown()
    assert _count_rgb(idle, guide.geometry(), (255, 255, 255), 120) > 20, "the guide's text is drawn"
    assert _count_rgb(idle, guide.geometry(), lit_green) == 0
    assert _count_rgb(idle, QtCore.QRect(0, 0, 640, guide.geometry().top() - 1), (255, 255, 255), 120) == 0

    guide.show_hand(SimpleNamespace(active=True, pinch_ratio=0.1))   # type: ignore[arg-type]
    assert guide.lit == "pinch"
    assert _count_rgb(shown(), guide.geometry(), lit_green) > 50, "the lit step appears at once"
    guide.show_hand(None)
    assert _count_rgb(shown(), guide.geometry(), lit_green) == 0, "and goes with the hand"

    height_wide = guide.height()
    pane.resize(330, 400)
    qtbot.waitUntil(lambda: guide.height() > height_wide, timeout=2000)
    narrow = shown()
    assert pane.rect().contains(guide.geometry())
    below = guide.geometry().adjusted(0, guide.height() // 2, 0, 0)
    assert _count_rgb(narrow, below, (255, 255, 255), 120) > 10, "the wrapped text fills the taller guide"
