"""Episode review: scrub a demonstration, trim its ends, tag it, note it, drop the last take.

The widget holds no files: it shows what the control worker loaded (step times and the
review) and asks for changes through signals; the worker writes the review beside the
recording (never into it) and sends the list back. Moving the cursor asks for the pose at
that time, which the 3D view shows as the ghost arm.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

_TAG_CHOICES = (("—", None), ("success", "success"), ("failure", "failure"))
DELETE_LAST_KEY = QtCore.Qt.Key.Key_Backspace


class EpisodeReviewWidget(QtWidgets.QWidget):
    cursor_moved = QtCore.Signal(int)                       # step index under the cursor
    review_requested = QtCore.Signal(str, object, object, str)  # name, tag or None, (start, end) s or None, note
    delete_last_requested = QtCore.Signal()
    speed_changed = QtCore.Signal(float)                    # replay speed scale, 0.1–1.0
    timing_changed = QtCore.Signal(str)                     # replay pace: recorded | fixed
    as_recorded_changed = QtCore.Signal(bool)               # True: P replays the joints as recorded

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        layout = QtWidgets.QGridLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.timeline = QtWidgets.QSlider(QtCore.Qt.Orientation.Horizontal)
        self.timeline.setToolTip("Scrub the selected demonstration; the 3D view shows the pose at the cursor")
        self.time_label = QtWidgets.QLabel("–")
        self.start_button = QtWidgets.QPushButton("Start here")
        self.end_button = QtWidgets.QPushButton("End here")
        self.trim_label = QtWidgets.QLabel("whole recording")
        self.tag_combo = QtWidgets.QComboBox()
        for label, value in _TAG_CHOICES:
            self.tag_combo.addItem(label, value)
        self.note_edit = QtWidgets.QLineEdit()
        self.note_edit.setPlaceholderText("note")
        self.save_button = QtWidgets.QPushButton("Save review")
        self.reset_trim_button = QtWidgets.QPushButton("Whole")
        for button in (self.start_button, self.end_button, self.save_button, self.reset_trim_button):
            button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        # three columns: the side panel is about 300 px wide, and four cut every button
        layout.addWidget(self.timeline, 0, 0, 1, 2)
        layout.addWidget(self.time_label, 0, 2)
        layout.addWidget(self.start_button, 1, 0)
        layout.addWidget(self.end_button, 1, 1)
        layout.addWidget(self.reset_trim_button, 1, 2)
        layout.addWidget(self.trim_label, 2, 0, 1, 3)
        layout.addWidget(self.tag_combo, 3, 0)
        layout.addWidget(self.note_edit, 3, 1, 1, 2)
        layout.addWidget(self.save_button, 4, 0, 1, 3)
        self.speed_spin = QtWidgets.QSpinBox()
        self.speed_spin.setRange(10, 100)
        self.speed_spin.setSingleStep(10)
        self.speed_spin.setValue(100)
        self.speed_spin.setSuffix(" % replay speed")
        self.speed_spin.setToolTip("P and L replay at this fraction of the recorded pace")
        self.speed_spin.valueChanged.connect(lambda pct: self.speed_changed.emit(pct / 100.0))
        self.timing_combo = QtWidgets.QComboBox()
        self.timing_combo.addItem("as recorded", "recorded")
        self.timing_combo.addItem("0.6 s a step", "fixed")
        self.timing_combo.setToolTip("The pace of P and L: each step when it was recorded, or every step "
                                     "0.6 s (Seed B's pace, for sparse recordings: a 30 Hz one takes 18x longer)")
        self.timing_combo.currentIndexChanged.connect(lambda _i: self.timing_changed.emit(self.timing))
        self.as_recorded_check = QtWidgets.QCheckBox("Replay the joints as recorded")
        self.as_recorded_check.setToolTip("Off: P moves the demonstration to where the cube and the destination "
                                          "are now (where the arm knows it). On: P repeats the recorded joints")
        self.as_recorded_check.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)   # Space stays the stop key
        self.as_recorded_check.toggled.connect(self.as_recorded_changed)
        replay_row = QtWidgets.QHBoxLayout()
        replay_row.addWidget(self.speed_spin, 1)
        replay_row.addWidget(QtWidgets.QLabel("pace"))
        replay_row.addWidget(self.timing_combo)
        layout.addLayout(replay_row, 6, 0, 1, 3)
        layout.addWidget(self.as_recorded_check, 7, 0, 1, 3)
        hint = QtWidgets.QLabel("Backspace: delete the last recording (kept in the library's .deleted folder)")
        hint.setStyleSheet("color: #666;")
        hint.setWordWrap(True)
        layout.addWidget(hint, 5, 0, 1, 3)
        self._name: str | None = None
        self._times_s = np.zeros(0)
        self._trim: list[float] | None = None
        self.timeline.valueChanged.connect(self._on_cursor)
        self.start_button.clicked.connect(lambda: self._set_trim_end(0))
        self.end_button.clicked.connect(lambda: self._set_trim_end(1))
        self.reset_trim_button.clicked.connect(self._reset_trim)
        self.save_button.clicked.connect(self.save)
        self.delete_shortcut = QtGui.QShortcut(QtGui.QKeySequence(DELETE_LAST_KEY), self)
        self.delete_shortcut.setContext(QtCore.Qt.ShortcutContext.WindowShortcut)
        self.delete_shortcut.activated.connect(self.delete_last_requested)
        self.show_episode(None, [], None, None, "")

    # -- inputs ----------------------------------------------------------------------------
    def show_episode(self, name: str | None, times_s: Sequence[float], tag: str | None,
                     trim_s: Sequence[float] | None, note: str) -> None:
        self._name = name
        t = np.asarray(times_s, dtype=float)
        self._times_s = t - t[0] if t.size else t
        self._trim = list(trim_s) if trim_s else None
        enabled = name is not None and t.size > 0
        for widget in (self.timeline, self.start_button, self.end_button, self.reset_trim_button, self.tag_combo,
                       self.note_edit, self.save_button):
            widget.setEnabled(enabled)
        self.timeline.blockSignals(True)
        self.timeline.setRange(0, max(int(t.size) - 1, 0))
        self.timeline.setValue(0)
        self.timeline.blockSignals(False)
        index = next((i for i, (_, value) in enumerate(_TAG_CHOICES) if value == tag), 0)
        self.tag_combo.setCurrentIndex(index)
        self.note_edit.setText(note)
        self._update_labels()

    def set_replay_choices(self, as_recorded: bool, timing: str) -> None:
        """The remembered choices, shown without asking for them again."""
        for widget in (self.as_recorded_check, self.timing_combo):
            widget.blockSignals(True)
        self.as_recorded_check.setChecked(as_recorded)
        self.timing_combo.setCurrentIndex(max(self.timing_combo.findData(timing), 0))
        for widget in (self.as_recorded_check, self.timing_combo):
            widget.blockSignals(False)

    # -- state -----------------------------------------------------------------------------
    @property
    def timing(self) -> str:
        return str(self.timing_combo.currentData())

    @property
    def duration_s(self) -> float:
        return float(self._times_s[-1]) if self._times_s.size else 0.0

    @property
    def cursor_s(self) -> float:
        return float(self._times_s[self.timeline.value()]) if self._times_s.size else 0.0

    @property
    def trim_s(self) -> tuple[float, float] | None:
        return (self._trim[0], self._trim[1]) if self._trim else None

    def _on_cursor(self, index: int) -> None:
        self._update_labels()
        self.cursor_moved.emit(int(index))

    def _set_trim_end(self, which: int) -> None:
        trim = self._trim or [0.0, self.duration_s]
        trim[which] = self.cursor_s
        if trim[0] >= trim[1]:
            self.trim_label.setText("start must come before end")
            self.trim_label.setStyleSheet("color: #c62828;")
            return
        self._trim = trim
        self._update_labels()

    def _reset_trim(self) -> None:
        self._trim = None
        self._update_labels()

    def _update_labels(self) -> None:
        self.time_label.setText(f"{self.cursor_s:.2f} / {self.duration_s:.2f} s" if self._times_s.size else "–")
        self.trim_label.setStyleSheet("")
        self.trim_label.setText(f"keeps {self._trim[0]:.2f}–{self._trim[1]:.2f} s" if self._trim
                                else "whole recording")

    def save(self) -> None:
        if self._name is None:
            return
        self.review_requested.emit(self._name, self.tag_combo.currentData(), self.trim_s, self.note_edit.text())
