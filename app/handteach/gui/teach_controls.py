"""Record / Play / Loop / Stop, as buttons and as keys R, P, L, Space and Esc.

The keys are window-wide shortcuts on the main window, so they work whichever of its
widgets has focus (the 3D view, a list, a combo box, a button). A text field that is being
typed into keeps its letters (Qt lets it claim them first), but Esc still stops.
"""

from __future__ import annotations

from collections.abc import Callable

from PySide6 import QtCore, QtGui, QtWidgets

_BUTTON_CSS = ("QPushButton {{ font-size: 15pt; font-weight: bold; padding: 8px 14px; {extra} }}"
               " QPushButton:disabled {{ color: #a0a0a0; }}")


def install_stop_keys(dialog: QtWidgets.QDialog, on_stop: Callable[[], None]) -> list[QtGui.QShortcut]:
    """Space and Esc stop the arm inside a modal dialog too (a modal dialog shadows the main
    window's shortcuts); Esc then closes the dialog as it always would. A text field there
    keeps its spaces (Qt lets it claim printable keys first)."""

    def escape() -> None:
        on_stop()
        dialog.reject()

    shortcuts = []
    for key, slot in (("Space", on_stop), ("Esc", escape)):
        shortcut = QtGui.QShortcut(QtGui.QKeySequence(key), dialog)
        shortcut.setContext(QtCore.Qt.ShortcutContext.WindowShortcut)
        shortcut.setAutoRepeat(False)
        shortcut.activated.connect(slot)
        shortcuts.append(shortcut)
    return shortcuts


class TeachControls(QtWidgets.QWidget):
    record_requested = QtCore.Signal()
    play_requested = QtCore.Signal()
    loop_toggled = QtCore.Signal(bool)
    stop_requested = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.record_button = QtWidgets.QPushButton("● Record (R)")
        self.play_button = QtWidgets.QPushButton("▶ Play (P)")
        self.loop_button = QtWidgets.QPushButton("⟳ Loop (L)")
        self.loop_button.setCheckable(True)
        self.stop_button = QtWidgets.QPushButton("■ Stop (Space)")
        for button in (self.record_button, self.play_button, self.loop_button, self.stop_button):
            # buttons never keep the focus, so Space is always the stop key, not "press button"
            button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
            layout.addWidget(button)
        self.record_button.setStyleSheet(_BUTTON_CSS.format(extra="color: #c62828;"))
        self.stop_button.setStyleSheet(_BUTTON_CSS.format(extra=""))
        self.play_button.setStyleSheet(_BUTTON_CSS.format(extra="color: #1f5fbf;"))
        self.loop_button.setStyleSheet(_BUTTON_CSS.format(extra="") + " QPushButton:checked { background: #2f7de0;"
                                                                      " color: white; }")
        self.record_button.clicked.connect(self.record_requested)
        self.play_button.clicked.connect(self.play_requested)
        self.loop_button.toggled.connect(self.loop_toggled)
        self.stop_button.clicked.connect(self.stop_requested)
        self._shortcuts: list[QtGui.QShortcut] = []
        self.set_state("Idle", can_play=False, loop=False)

    def install_shortcuts(self, window: QtWidgets.QWidget) -> list[QtGui.QShortcut]:
        """R, P, L on the whole window (every child widget); Space and Esc (stop) in every window
        of the application, the calibration wizard included (modal dialogs shadow them: those
        install their own, see :func:`install_stop_keys`)."""
        actions = {
            "R": self.record_requested.emit,
            "P": self.play_requested.emit,
            "L": self.loop_button.toggle,
            "Space": self.stop_requested.emit,
            "Esc": self.stop_requested.emit,
        }
        app_wide = {"Space", "Esc"}
        for key, slot in actions.items():
            shortcut = QtGui.QShortcut(QtGui.QKeySequence(key), window)
            shortcut.setContext(QtCore.Qt.ShortcutContext.ApplicationShortcut if key in app_wide
                                else QtCore.Qt.ShortcutContext.WindowShortcut)
            shortcut.setAutoRepeat(False)   # a held key must not toggle recording on and off
            shortcut.activated.connect(slot)
            self._shortcuts.append(shortcut)
        return self._shortcuts

    def set_state(self, state: str, can_play: bool, loop: bool) -> None:
        """Buttons follow the teach state: what can be started, what is running."""
        recording, playing = state == "Recording", state == "Playing"
        self.record_button.setText("● Stop recording (R)" if recording else "● Record (R)")
        self.record_button.setEnabled(not playing)
        self.play_button.setEnabled(can_play and not recording and not playing)
        self.play_button.setText("▶ Playing…" if playing else "▶ Play (P)")
        if self.loop_button.isChecked() != loop:
            self.loop_button.blockSignals(True)
            self.loop_button.setChecked(loop)
            self.loop_button.blockSignals(False)
        self.stop_button.setEnabled(True)
