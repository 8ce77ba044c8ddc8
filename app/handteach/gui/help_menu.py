"""The Help menu: the first-run guide again, the keyboard shortcuts, the data folder."""

from __future__ import annotations

import threading
from pathlib import Path

from PySide6 import QtCore, QtGui, QtWidgets

from handteach.paths import user_data_path

SHORTCUTS = (
    ("R", "start recording a demonstration; R again stops and saves it"),
    ("P", "play the selected demonstration (the arm first approaches its start)"),
    ("L", "loop: play the demonstration again and again"),
    ("Space or Esc", "STOP: the arm holds where it is (in every window)"),
    ("Fingers up", "the activation pose: the arm follows the hand"),
    ("Fist", "the arm lets go of the hand; after STOP, a fist then fingers up re-arms it"),
    ("Pinch", "thumb and index together close the gripper"),
)


def shortcuts_html() -> str:
    rows = "".join(f"<tr><td style='padding-right:14px'><b>{key}</b></td><td>{what}</td></tr>"
                   for key, what in SHORTCUTS)
    return f"<table>{rows}</table>"


class HelpMenu(QtCore.QObject):
    guide_toggled = QtCore.Signal(bool)
    _folder_ready = QtCore.Signal(str, str)   # folder, error ("" when it is there)

    def __init__(self, window: QtWidgets.QMainWindow, bar: QtWidgets.QMenuBar) -> None:
        super().__init__(window)
        self.window = window
        self.menu = bar.addMenu("&Help")
        self.guide_action = self.menu.addAction("Getting started guide")
        self.guide_action.setCheckable(True)
        self.guide_action.setChecked(getattr(window, "guide", None) is not None and not window.guide.isHidden())
        self.guide_action.toggled.connect(self.guide_toggled)
        self.shortcuts_action = self.menu.addAction("Keyboard shortcuts and gestures…")
        self.shortcuts_action.triggered.connect(self.show_shortcuts)
        self.folder_action = self.menu.addAction("Open the data folder")
        self.folder_action.setToolTip(str(user_data_path()))
        self.folder_action.triggered.connect(self.open_data_folder)
        self._folder_ready.connect(self._on_folder_ready)
        self.shortcuts_dialog: QtWidgets.QMessageBox | None = None
        self.opened_urls: list[QtCore.QUrl] = []

    def set_guide_shown(self, shown: bool) -> None:
        if self.guide_action.isChecked() != shown:
            self.guide_action.blockSignals(True)
            self.guide_action.setChecked(shown)
            self.guide_action.blockSignals(False)

    @QtCore.Slot()
    def show_shortcuts(self) -> None:
        # not modal: the keys keep working on the window behind it
        if self.shortcuts_dialog is None:
            box = QtWidgets.QMessageBox(self.window)
            box.setWindowTitle("Keyboard shortcuts and gestures")
            box.setTextFormat(QtCore.Qt.TextFormat.RichText)
            box.setText(shortcuts_html())
            box.setStandardButtons(QtWidgets.QMessageBox.StandardButton.Close)
            box.setModal(False)
            self.shortcuts_dialog = box
        self.shortcuts_dialog.show()
        self.shortcuts_dialog.raise_()

    @QtCore.Slot()
    def open_data_folder(self) -> None:
        folder = user_data_path()

        def make() -> None:   # the disk, off the GUI thread
            try:
                folder.mkdir(parents=True, exist_ok=True)
                self._folder_ready.emit(str(folder), "")
            except OSError as exc:
                self._folder_ready.emit(str(folder), exc.strerror or str(exc))

        threading.Thread(target=make, name="help-data-folder", daemon=True).start()

    @QtCore.Slot(str, str)
    def _on_folder_ready(self, folder: str, error: str) -> None:
        status = self.window.statusBar()
        if error:
            status.showMessage(f"cannot open the data folder {folder}: {error}", 10000)
            return
        url = QtCore.QUrl.fromLocalFile(str(Path(folder)))
        self.opened_urls.append(url)
        if not QtGui.QDesktopServices.openUrl(url):
            status.showMessage(f"the data folder is {folder} (no file manager to open it)", 15000)
        else:
            status.showMessage(f"data folder: {folder}", 10000)
