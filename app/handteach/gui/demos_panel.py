"""The demonstrations panel: list, rename, delete, select for playback; the selected one's
figures (duration, path, speed, jerk, holds, gripper events, success) and a small speed plot.

The panel only shows entries and asks for changes; the control worker does the disk work
(listing, loading, renaming, deleting) and computes the figures on its own thread and
sends them back.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

if TYPE_CHECKING:
    from handteach.teach.demo_figures import DemoFigures
    from handteach.teach.store import DemoEntry


def figures_text(f: DemoFigures) -> str:
    success = "—" if f.success is None else ("placed" if f.success else "missed")
    error = "" if f.placement_error_m is None else f" ({1000 * f.placement_error_m:.0f} mm)"
    return (f"{f.modality}, {f.duration_s:.1f} s, path {f.path_length_m:.2f} m, mean {f.mean_speed_m_s:.2f} m/s, "
            f"jerk {f.rms_jerk_m_s3:.0f} m/s³, {f.holds} hold(s), {f.gripper_events} gripper event(s), "
            f"success: {success}{error}")


def entry_label(entry: DemoEntry) -> str:
    if entry.error:
        return f"{entry.name}  — unreadable"
    steps = f"{entry.steps} steps" if entry.steps is not None else "?"
    duration = f", {entry.duration_s:.1f} s" if entry.duration_s is not None else ""
    robot = f", {entry.robot}" if entry.robot else ""
    robot += f", {entry.modality}" if entry.modality else ""
    recovered = " (recovered)" if entry.recovered else ""
    return f"{entry.name}  — {steps}{duration}{robot}{recovered}"


class DemosPanel(QtWidgets.QGroupBox):
    selected = QtCore.Signal(str)              # "" when nothing is selected
    rename_requested = QtCore.Signal(str, str)  # old, new
    delete_requested = QtCore.Signal(str)
    refresh_requested = QtCore.Signal()
    stop_requested = QtCore.Signal()            # Space or Esc while one of its dialogs is open

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Demonstrations", parent)
        layout = QtWidgets.QVBoxLayout(self)
        self.list = QtWidgets.QListWidget()
        self.list.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.SingleSelection)
        layout.addWidget(self.list)
        buttons = QtWidgets.QHBoxLayout()
        self.rename_button = QtWidgets.QPushButton("Rename…")
        self.delete_button = QtWidgets.QPushButton("Delete")
        self.refresh_button = QtWidgets.QPushButton("Refresh")
        for button in (self.rename_button, self.delete_button, self.refresh_button):
            button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
            buttons.addWidget(button)
        layout.addLayout(buttons)
        self.figures_label = QtWidgets.QLabel("")
        self.figures_label.setWordWrap(True)
        layout.addWidget(self.figures_label)
        self.speed_plot = pg.PlotWidget()
        self.speed_plot.setFixedHeight(90)
        self.speed_plot.setLabel("left", "m/s")
        self.speed_plot.setLabel("bottom", "s")
        self.speed_plot.setMouseEnabled(x=False, y=False)
        self.speed_plot.hideButtons()
        self._speed_curve = self.speed_plot.plot([], [], pen=pg.mkPen("#6a1b9a", width=1.5))
        layout.addWidget(self.speed_plot)
        self.message_label = QtWidgets.QLabel("")
        self.message_label.setWordWrap(True)
        layout.addWidget(self.message_label)
        self.empty_label = QtWidgets.QLabel("No demonstrations yet. Press R to record one with your hand, "
                                            "R again to stop; P plays the selected one, L loops it.")
        self.empty_label.setWordWrap(True)
        self.empty_label.setStyleSheet("color: #666;")
        layout.insertWidget(1, self.empty_label)
        self._entries: dict[str, DemoEntry] = {}
        self._pending_select: str | None = None
        self.active_dialog: QtWidgets.QDialog | None = None   # the rename or delete question while open
        self.list.currentItemChanged.connect(self._on_current_changed)
        self.rename_button.clicked.connect(self._ask_rename)
        self.delete_button.clicked.connect(self._ask_delete)
        self.refresh_button.clicked.connect(self.refresh_requested)
        self._update_buttons()
        self.set_figures(None)

    # -- inputs ----------------------------------------------------------------------------
    def set_figures(self, figures: DemoFigures | None) -> None:
        """The selected demonstration's figures (from the control worker), or None to clear."""
        self.figures = figures
        self.figures_label.setText(figures_text(figures) if figures is not None else "")
        self.speed_plot.setVisible(figures is not None)
        if figures is not None:
            self._speed_curve.setData(figures.time_s, figures.speed_m_s)
        else:
            self._speed_curve.setData([], [])

    def set_entries(self, entries: Sequence[DemoEntry], select: str | None = None) -> None:
        keep = select if select is not None else self.current_name()
        self.list.blockSignals(True)
        self.list.clear()
        self._entries = {e.name: e for e in entries}
        row_to_select = -1
        for row, entry in enumerate(entries):
            item = QtWidgets.QListWidgetItem(entry_label(entry))
            item.setData(QtCore.Qt.ItemDataRole.UserRole, entry.name)
            if entry.error:
                item.setToolTip(entry.error)
                item.setFlags(item.flags() & ~QtCore.Qt.ItemFlag.ItemIsSelectable)
            self.list.addItem(item)
            if entry.name == keep:
                row_to_select = row
        self.list.blockSignals(False)
        self.empty_label.setVisible(not entries)
        if row_to_select >= 0:
            self.list.setCurrentRow(row_to_select)
            if keep != select:
                # unchanged selection: do not reload it
                self._update_buttons()
                return
            self._on_current_changed(self.list.currentItem(), None)
        else:
            self._update_buttons()

    def show_message(self, text: str, error: bool = False) -> None:
        self.message_label.setStyleSheet("color: #c62828;" if error else "")
        self.message_label.setText(text)

    def current_name(self) -> str | None:
        item = self.list.currentItem()
        return str(item.data(QtCore.Qt.ItemDataRole.UserRole)) if item is not None else None

    def names(self) -> list[str]:
        return list(self._entries)

    # -- actions ---------------------------------------------------------------------------
    def _on_current_changed(self, current: QtWidgets.QListWidgetItem | None, _previous: object) -> None:
        self._update_buttons()
        self.selected.emit(str(current.data(QtCore.Qt.ItemDataRole.UserRole)) if current is not None else "")

    def _update_buttons(self) -> None:
        has = self.current_name() is not None
        self.rename_button.setEnabled(has)
        self.delete_button.setEnabled(has)

    def _ask_rename(self) -> None:
        old = self.current_name()
        if old is None:
            return
        dialog = QtWidgets.QInputDialog(self)
        dialog.setWindowTitle("Rename demonstration")
        dialog.setLabelText("New name:")
        dialog.setTextValue(old)
        ok = self._exec(dialog) == QtWidgets.QDialog.DialogCode.Accepted
        new = dialog.textValue().strip()
        if ok and new and new != old:
            self.rename_requested.emit(old, new)

    def _ask_delete(self) -> None:
        name = self.current_name()
        if name is None:
            return
        buttons = QtWidgets.QMessageBox.StandardButton
        dialog = QtWidgets.QMessageBox(QtWidgets.QMessageBox.Icon.Question, "Delete demonstration",
                                       f"Delete '{name}'? This cannot be undone.", buttons.Yes | buttons.No, self)
        dialog.setDefaultButton(buttons.No)
        self._exec(dialog)
        if dialog.clickedButton() is dialog.button(buttons.Yes):
            self.delete_requested.emit(name)

    def _exec(self, dialog: QtWidgets.QDialog) -> int:
        """Run a modal question in which Space and Esc still stop the arm."""
        from handteach.gui.teach_controls import install_stop_keys

        install_stop_keys(dialog, self.stop_requested.emit)
        self.active_dialog = dialog
        try:
            return dialog.exec()
        finally:
            self.active_dialog = None
            dialog.deleteLater()
