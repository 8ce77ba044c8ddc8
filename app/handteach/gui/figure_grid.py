"""Label + value rows that fit a narrow side panel: a value too long is elided, and its
whole text is in the tooltip; a joint table in as many columns as fit.

Panels add their rows with :meth:`FigureGrid.add_row`, so a new figure (a ROS topic, a
headset address) is one line and never pushes the panel wider than the window gives it.
"""

from __future__ import annotations

from collections.abc import Sequence

from PySide6 import QtCore, QtGui, QtWidgets


class ElidedLabel(QtWidgets.QLabel):
    """A one-line label that shows as much of its text as fits ("…" at the end) and carries
    the whole text in its tooltip whenever it is cut."""

    def __init__(self, text: str = "", parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self._full_text = ""
        self._own_tooltip = ""
        self.setSizePolicy(QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Preferred)
        self.setText(text)

    def full_text(self) -> str:
        return self._full_text

    def text(self) -> str:  # type: ignore[override]
        """The whole text (what is shown may end in "…": ``QLabel.text(label)``)."""
        return self._full_text

    def setText(self, text: str) -> None:  # type: ignore[override]
        self._full_text = text
        self._refresh()

    def set_explanation(self, tooltip: str) -> None:
        """A tooltip of its own (shown below the whole text when the text is cut)."""
        self._own_tooltip = tooltip
        self._refresh()

    def is_elided(self) -> bool:
        return super().text() != self._full_text

    def minimumSizeHint(self) -> QtCore.QSize:
        hint = super().minimumSizeHint()
        return QtCore.QSize(min(hint.width(), self.fontMetrics().horizontalAdvance("…") * 4), hint.height())

    def sizeHint(self) -> QtCore.QSize:
        margins = self.contentsMargins()
        width = self.fontMetrics().horizontalAdvance(self._full_text) + margins.left() + margins.right() + 2
        return QtCore.QSize(width, super().sizeHint().height())

    def resizeEvent(self, event: QtGui.QResizeEvent) -> None:
        super().resizeEvent(event)
        self._refresh()

    def _refresh(self) -> None:
        width = self.contentsRect().width()
        shown = self.fontMetrics().elidedText(self._full_text, QtCore.Qt.TextElideMode.ElideRight, max(width, 0))
        super().setText(shown)
        tips = [t for t in ((self._full_text if shown != self._full_text else ""), self._own_tooltip) if t]
        self.setToolTip("\n".join(tips))


class FigureGrid(QtWidgets.QWidget):
    """Rows of (name, value): names take what they need, values the rest of the width."""

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.grid = QtWidgets.QGridLayout(self)
        self.grid.setContentsMargins(0, 0, 0, 0)
        self.grid.setHorizontalSpacing(8)
        self.grid.setVerticalSpacing(3)
        self.grid.setColumnStretch(1, 1)
        self.names: dict[str, QtWidgets.QLabel] = {}

    def add_row(self, name: str, value: QtWidgets.QWidget | str = "–", tooltip: str = "") -> QtWidgets.QWidget:
        """A row; a plain string becomes an :class:`ElidedLabel`. Returns the value widget."""
        row = self.grid.rowCount()
        label = QtWidgets.QLabel(name)
        label.setAlignment(QtCore.Qt.AlignmentFlag.AlignLeft | QtCore.Qt.AlignmentFlag.AlignVCenter)
        if tooltip:
            label.setToolTip(tooltip)
        widget = ElidedLabel(value) if isinstance(value, str) else value
        if isinstance(widget, QtWidgets.QComboBox):
            fit_combo(widget)
        if tooltip and isinstance(widget, ElidedLabel):
            widget.set_explanation(tooltip)
        self.grid.addWidget(label, row, 0)
        self.grid.addWidget(widget, row, 1)
        self.names[name] = label
        return widget

    def add_wide(self, widget: QtWidgets.QWidget) -> QtWidgets.QWidget:
        """A widget across both columns (a message, a table)."""
        self.grid.addWidget(widget, self.grid.rowCount(), 0, 1, 2)
        return widget


def fit_combo(combo: QtWidgets.QComboBox, min_chars: int = 12) -> None:
    """A combo box as narrow as its column: its longest item no longer sets the panel's
    width; the list shows whole items and the tooltip the chosen one."""
    combo.setSizeAdjustPolicy(QtWidgets.QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
    combo.setMinimumContentsLength(min_chars)

    def show_choice(_index: int) -> None:
        combo.setToolTip(combo.currentText())

    combo.currentIndexChanged.connect(show_choice)
    show_choice(combo.currentIndex())


def short_joint_names(names: Sequence[str]) -> list[str]:
    """Joint names without the prefix they all share ('panda_joint1' → 'joint1')."""
    names = list(names)
    if len(names) < 2:
        return names
    prefix = names[0]
    for name in names[1:]:
        while not name.startswith(prefix):
            prefix = prefix[:-1]
    cut = prefix.rfind("_") + 1   # cut at a word boundary only
    return [n[cut:] or n for n in names]


class JointTable(QtWidgets.QWidget):
    """Joint name and angle pairs, two pairs a row: seven joints take four short rows."""

    COLUMNS = 2

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.grid = QtWidgets.QGridLayout(self)
        self.grid.setContentsMargins(0, 0, 0, 0)
        self.grid.setHorizontalSpacing(6)
        self.grid.setVerticalSpacing(1)
        self.names: list[ElidedLabel] = []
        self.values: list[QtWidgets.QLabel] = []
        self._joint_names: list[str] = []

    def set_joints(self, names: Sequence[str]) -> None:
        if list(names) == self._joint_names:
            return
        self._joint_names = list(names)
        for widget in [*self.names, *self.values]:
            self.grid.removeWidget(widget)
            widget.deleteLater()
        self.names, self.values = [], []
        mono = QtGui.QFontDatabase.systemFont(QtGui.QFontDatabase.SystemFont.FixedFont)
        for i, (full, short) in enumerate(zip(self._joint_names, short_joint_names(self._joint_names), strict=True)):
            row, col = divmod(i, self.COLUMNS)
            name = ElidedLabel(short)
            name.set_explanation(full)
            name.setStyleSheet("color: #555;")
            value = QtWidgets.QLabel("–")
            value.setFont(mono)
            value.setAlignment(QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter)
            # room for "-3.14" whatever the value: the table never shifts as the arm moves, and a
            # fixed size spares the window a layout pass for each new value
            metrics = QtGui.QFontMetrics(mono)
            value.setFixedSize(metrics.horizontalAdvance("+0.00") + 4, metrics.height() + 2)
            self.grid.addWidget(name, row, 2 * col)
            self.grid.addWidget(value, row, 2 * col + 1)
            self.names.append(name)
            self.values.append(value)
        for col in range(self.COLUMNS):
            self.grid.setColumnStretch(2 * col, 1)

    def set_values(self, q_rad: Sequence[float] | None) -> None:
        for i, label in enumerate(self.values):
            label.setText("–" if q_rad is None or i >= len(q_rad) else f"{float(q_rad[i]):+.2f}")

    def text(self) -> str:
        """The values as one line (tests, logs)."""
        return " ".join(v.text() for v in self.values)
