"""The program panel: build a program (its text, with a step picker), open and save it, check
it, run and stop it; while it runs the current step is lit, a wait says which gestures it waits
for, and each run's outcome and branches are listed.

The panel knows nothing of the arm: Run asks the window (``run_requested`` with the text), which
checks it against the library, turns live control off and hands it to the program worker; the
worker's events come back to :meth:`on_event` and :meth:`on_finished`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from PySide6 import QtCore, QtGui, QtWidgets

from handteach.teach.program import ProgramEvent, ProgramProblem, ProgramRun, outline, parse_program

STARTER = """\
name = "my program"
adapt = true             # replays adapted to where the objects are now
steps = [
    "gripper open",
    "choose 30",
    "  on thumbs_up",
    "    play NAME",
    "  on victory",
    "    home",
    "end",
]
"""
STEP_TEMPLATES = ("play {demo}", "home", "gripper open", "gripper close", "pause 1", "wait gesture thumbs_up 30",
                  "choose 30", "  on thumbs_up", "  on victory", "  on timeout", "repeat 2", "repeat until gesture "
                  "thumbs_down", "end")
LIT = QtGui.QColor("#ffe08a")


class ProgramPanel(QtWidgets.QGroupBox):
    run_requested = QtCore.Signal(str)      # the program's text
    stop_requested = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Program", parent)
        self.path: Path | None = None
        self.demo_names: list[str] = []
        self.running = False
        self.current_line = 0
        layout = QtWidgets.QVBoxLayout(self)
        self.editor = QtWidgets.QPlainTextEdit(STARTER)
        self.editor.setFont(QtGui.QFontDatabase.systemFont(QtGui.QFontDatabase.SystemFont.FixedFont))
        self.editor.setMinimumHeight(120)
        layout.addWidget(self.editor, 2)
        add_row = QtWidgets.QHBoxLayout()
        self.step_combo = QtWidgets.QComboBox()
        self.add_button = QtWidgets.QPushButton("Add step")
        add_row.addWidget(self.step_combo, 1)
        add_row.addWidget(self.add_button)
        layout.addLayout(add_row)
        buttons = QtWidgets.QHBoxLayout()
        self.open_button = QtWidgets.QPushButton("Open…")
        self.save_button = QtWidgets.QPushButton("Save…")
        self.check_button = QtWidgets.QPushButton("Check")
        self.run_button = QtWidgets.QPushButton("Run")
        self.stop_button = QtWidgets.QPushButton("Stop")
        # two rows: five buttons side by side do not fit the side panel's width
        run_row = QtWidgets.QHBoxLayout()
        for row, row_buttons in ((buttons, (self.open_button, self.save_button, self.check_button)),
                                 (run_row, (self.run_button, self.stop_button))):
            for button in row_buttons:
                button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)   # Space stays STOP
                row.addWidget(button)
            layout.addLayout(row)
        self.steps_list = QtWidgets.QListWidget()
        self.steps_list.setMinimumHeight(90)
        layout.addWidget(self.steps_list, 1)
        self.status = QtWidgets.QLabel("")
        self.status.setWordWrap(True)
        layout.addWidget(self.status)
        self.log_list = QtWidgets.QListWidget()
        self.log_list.setMaximumHeight(80)
        layout.addWidget(self.log_list)
        self._branches: list[str] = []
        self._fill_templates()
        self.add_button.clicked.connect(self._add_step)
        self.open_button.clicked.connect(self._open)
        self.save_button.clicked.connect(self._save)
        self.check_button.clicked.connect(lambda: self.check())
        self.run_button.clicked.connect(lambda: self.run_requested.emit(self.editor.toPlainText()))
        self.stop_button.clicked.connect(self.stop_requested.emit)
        self.set_running(False)
        self.check()

    # -- building ---------------------------------------------------------------------------
    def set_demo_names(self, names: Sequence[str]) -> None:
        self.demo_names = list(names)
        self._fill_templates()

    def _fill_templates(self) -> None:
        self.step_combo.clear()
        for template in STEP_TEMPLATES:
            if "{demo}" in template:
                for name in self.demo_names or ["NAME"]:
                    self.step_combo.addItem(template.format(demo=name))
            else:
                self.step_combo.addItem(template)

    def _add_step(self) -> None:
        """The chosen step as a new line just before the steps' closing bracket."""
        step = self.step_combo.currentText()
        text = self.editor.toPlainText()
        close = text.rfind("]")
        line = f'    "{step}",\n'
        text = text[:close] + line + text[close:] if close >= 0 else text + f"steps = [\n{line}]\n"
        self.editor.setPlainText(text)
        self.check()

    def set_text(self, text: str, path: Path | None = None) -> None:
        self.editor.setPlainText(text)
        self.path = path
        self.check()

    def _open(self) -> None:
        name, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Open a program", "", "Programs (*.toml)")
        if name:
            self.set_text(Path(name).read_text(encoding="utf-8"), Path(name))

    def _save(self) -> None:
        name, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save the program", str(self.path or "program.toml"),
                                                        "Programs (*.toml)")
        if name:
            self.save_to(Path(name))

    def save_to(self, path: Path) -> None:
        path.write_text(self.editor.toPlainText(), encoding="utf-8")
        self.path = path
        self.status.setText(f"saved {path.name}")

    # -- checking ---------------------------------------------------------------------------
    def check(self) -> list[ProgramProblem]:
        """Check the text against the library's demonstrations; list its steps or its problems."""
        program, problems = parse_program(self.editor.toPlainText(), self.demo_names or None)
        self.steps_list.clear()
        if program is None:
            for problem in problems:
                item = QtWidgets.QListWidgetItem(f"⚠ {problem}")
                item.setForeground(QtGui.QColor("#a01818"))
                self.steps_list.addItem(item)
            self.status.setText(f"{len(problems)} problem(s)")
        else:
            for line, depth, text in outline(program.steps):
                item = QtWidgets.QListWidgetItem(f"{line:3d}  {'   ' * depth}{text}")
                item.setData(QtCore.Qt.ItemDataRole.UserRole, line)
                self.steps_list.addItem(item)
            if not self.running:
                self.status.setText("ready")
        return problems

    # -- running ----------------------------------------------------------------------------
    def set_running(self, running: bool) -> None:
        self.running = running
        self.run_button.setEnabled(not running)
        self.stop_button.setEnabled(running)
        self.editor.setReadOnly(running)
        for button in (self.add_button, self.open_button, self.check_button):
            button.setEnabled(not running)
        if running:
            self._branches = []
            self.check()
        else:
            self.light(0)

    def light(self, line: int) -> None:
        """Light the step of this line (0: none)."""
        self.current_line = line
        for row in range(self.steps_list.count()):
            item = self.steps_list.item(row)
            on = line != 0 and item.data(QtCore.Qt.ItemDataRole.UserRole) == line
            item.setBackground(LIT if on else QtGui.QBrush())
            if on:
                self.steps_list.scrollToItem(item)

    def lit_text(self) -> str:
        for row in range(self.steps_list.count()):
            item = self.steps_list.item(row)
            if self.current_line and item.data(QtCore.Qt.ItemDataRole.UserRole) == self.current_line:
                return item.text()
        return ""

    @QtCore.Slot(object)
    def on_event(self, event: ProgramEvent) -> None:
        if event.kind in ("step", "branch"):
            self.light(event.line)
        if event.kind == "waiting":
            limit = f" (at most {event.timeout_s:g} s)" if event.timeout_s is not None else ""
            self.status.setText(f"line {event.line}: waiting for {' or '.join(event.gestures)}{limit}")
        elif event.kind == "branch":
            self._branches.append(f"{event.text}")
            self.status.setText(f"chose {event.text}")
        elif event.kind in ("replay", "ignored", "failed", "timeout", "stopped", "done"):
            self.status.setText(event.text)

    @QtCore.Slot(object)
    def on_finished(self, record: ProgramRun) -> None:
        self.set_running(False)
        branches = ", ".join(f"line {b['line']} → {b['chose']}" for b in record.branches) or "no branch"
        text = f"{record.outcome}: {branches}" + (f"; line {record.error_line}: {record.error}" if record.error else "")
        self.log_list.insertItem(0, text)
        self.status.setText(text)

    def show_problems(self, problems: Sequence[Any]) -> None:
        self.check()
        self.status.setText("not run: " + "; ".join(str(p) for p in problems))
