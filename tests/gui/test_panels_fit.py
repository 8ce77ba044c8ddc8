"""Every arm's figures fit the side panels: screenshots of the window with each arm, at the
default and at a small window size, and no label cut without its whole text in a tooltip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PySide6 import QtCore, QtGui, QtWidgets

from handteach.gui.figure_grid import ElidedLabel, FigureGrid, JointTable, short_joint_names
from handteach.gui.mode_indicator import IndicatorState
from handteach.robot.profile import load_profile

pytest.importorskip("pytestqt")


def _plain(label: QtWidgets.QLabel) -> str:
    if label.textFormat() == QtCore.Qt.TextFormat.PlainText or not QtGui.Qt.mightBeRichText(label.text()):
        return label.text()
    doc = QtGui.QTextDocument()
    doc.setHtml(label.text())
    return doc.toPlainText()


def label_is_cut(label: QtWidgets.QLabel) -> bool:
    """True where the label shows less than its text (cut on the right or at the bottom)."""
    if isinstance(label, ElidedLabel):
        return label.is_elided()
    text = label.text()
    if not text or not label.pixmap().isNull():
        return False
    room = label.contentsRect()
    indent = max(label.indent(), 0) + 2 * label.margin()
    width, height = room.width() - indent, room.height()
    if QtGui.Qt.mightBeRichText(text) and label.textFormat() != QtCore.Qt.TextFormat.PlainText:
        doc = QtGui.QTextDocument()
        doc.setDefaultFont(label.font())
        doc.setDocumentMargin(0)
        doc.setHtml(text)
        if label.wordWrap():
            doc.setTextWidth(width)
            return doc.size().height() > height + 1 or doc.idealWidth() > width + 1
        return doc.idealWidth() > width + 1 or doc.size().height() > height + 1
    metrics = label.fontMetrics()
    if label.wordWrap():
        needed = metrics.boundingRect(QtCore.QRect(0, 0, width, 100000),
                                      int(QtCore.Qt.TextFlag.TextWordWrap), text).height()
        return needed > height + 1
    lines = text.splitlines() or [text]
    too_low = metrics.height() * len(lines) > height + 1   # rows squashed together
    return too_low or max(metrics.horizontalAdvance(line) for line in lines) > width + 1


def cut_without_tooltip(window: QtWidgets.QWidget) -> list[str]:
    problems = []
    for label in window.findChildren(QtWidgets.QLabel):
        if not label.isVisibleTo(window) or not label_is_cut(label):
            continue
        whole = label.full_text() if isinstance(label, ElidedLabel) else _plain(label)
        tip = label.toolTip()
        if not tip or (isinstance(label, ElidedLabel) and whole not in tip):
            problems.append(f"{whole!r} is cut to {label.width()} px with no tooltip")
    for button in window.findChildren(QtWidgets.QPushButton):
        if button.isVisibleTo(window) and button.sizeHint().width() > button.width() + 1 and not button.toolTip():
            problems.append(f"button {button.text()!r} is cut ({button.width()} of {button.sizeHint().width()} px)")
    return problems


def _open(qtbot, robot: str):
    from handteach.gui.main_window import MainWindow

    window = MainWindow(robot=robot, backend="sim", source="demo", connect=True, start_source=True,
                        remember=False)
    qtbot.addWidget(window)
    window.show()
    qtbot.waitExposed(window)
    dof = load_profile(robot).dof
    panel = window.device_panel
    qtbot.waitUntil(lambda: len(panel.joint_table.values) == dof and "–" not in panel.joint_table.text(),
                    timeout=30000)
    return window


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_every_arms_figures_fit_the_panels(qtbot, robot: str, tmp_path: Path) -> None:
    window = _open(qtbot, robot)
    try:
        profile = load_profile(robot)
        panel = window.device_panel
        # the joint table shows every joint, with the arm's own (shortened) names and angles
        assert [n.full_text() for n in panel.joint_table.names] == short_joint_names(profile.arm_joints)
        window.stop_source()   # no hand re-arms the arm: it holds, and its angles can be compared
        window.stop()
        qtbot.waitUntil(lambda: not window.device_worker.device.state().moving, timeout=10000)
        qtbot.wait(500)   # a snapshot of the still arm reaches the panel
        q_shown = np.array([float(v.text()) for v in panel.joint_table.values])
        q_arm = np.asarray(window.device_worker.device.state().q_rad)
        assert np.max(np.abs(q_shown - q_arm)) <= 0.006   # two decimals
        for size in [(1500, 900), (1280, 760)]:
            window.resize(*size)
            qtbot.wait(300)
            shot = tmp_path / f"{robot}-{size[0]}x{size[1]}.png"
            assert window.grab_window().save(str(shot))
            image = QtGui.QImage(str(shot))
            assert not image.isNull() and image.width() == window.width()
            problems = cut_without_tooltip(window)
            # the longest tile texts: PAUSED with its hint, RECORDING, DISCONNECTED (set here, with the
            # window's own refresh held off meanwhile)
            window._indicator_timer.stop()
            window.mode_indicator.set_state(IndicatorState("Recording", False, "cartesian", False, "disconnected",
                                                           control_paused=True))
            qtbot.wait(100)
            problems += cut_without_tooltip(window.mode_indicator)
            window._indicator_timer.start()
            assert not problems, f"{robot} at {size}: " + "; ".join(problems)
            # every figure row of the arm panel is inside the panel and the visible side column
            right = min(panel.mapTo(window, QtCore.QPoint(panel.width(), 0)).x(),
                        window.side_scroll.viewport().mapTo(window, QtCore.QPoint(
                            window.side_scroll.viewport().width(), 0)).x())
            for widget in [panel.status_label, panel.latency_label, panel.capture_label, *panel.joint_table.values,
                           panel.disconnect_button, panel.stop_button]:
                assert widget.mapTo(window, QtCore.QPoint(widget.width(), 0)).x() <= right
    finally:
        window.close()


def test_an_elided_value_carries_its_whole_text_in_the_tooltip(qtbot) -> None:
    rng = np.random.default_rng(18)
    grid = FigureGrid()
    qtbot.addWidget(grid)
    value = grid.add_row("Topic", "–", "where the arm's state comes from")
    grid.setFixedWidth(220)
    grid.show()
    qtbot.waitExposed(grid)
    for _ in range(30):
        n = int(rng.integers(1, 80))
        text = "".join(rng.choice(list("abcdefghij/_ :0123456789"), n))
        value.setText(text)
        qtbot.wait(1)
        shown = QtWidgets.QLabel.text(value)
        if value.is_elided():
            assert shown.endswith("…") and text in value.toolTip()
            assert value.fontMetrics().horizontalAdvance(shown) <= value.contentsRect().width()
        else:
            assert shown == text and text not in value.toolTip().replace("where the arm's state comes from", "")
        assert "where the arm's state comes from" in value.toolTip()


def test_joint_table_names_share_no_prefix(qtbot) -> None:
    table = JointTable()
    qtbot.addWidget(table)
    table.set_joints([f"panda_joint{i}" for i in range(1, 8)])
    assert [n.full_text() for n in table.names] == [f"joint{i}" for i in range(1, 8)]
    assert all(f"panda_joint{i}" in n.toolTip() for i, n in enumerate(table.names, start=1))
    table.set_values([0.1] * 7)
    assert table.text() == " ".join(["+0.10"] * 7)
