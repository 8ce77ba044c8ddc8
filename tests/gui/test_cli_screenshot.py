"""``handteach gui --screenshot PNG --quit-after S`` saves the whole window and exits."""

from __future__ import annotations

import argparse

import pytest
from PySide6 import QtGui

pytest.importorskip("pytestqt")


def test_gui_command_saves_a_screenshot_and_quits(qtbot, tmp_path) -> None:
    from gui_helpers import wait_threads_gone

    from handteach.gui.app import run_gui

    path = tmp_path / "shot.png"
    args = argparse.Namespace(robot="px100", source="demo", screenshot=str(path), quit_after=3.0)
    assert run_gui(args) == 0
    image = QtGui.QImage(str(path))
    assert not image.isNull() and image.width() > 800 and image.height() > 500
    assert wait_threads_gone() == []
