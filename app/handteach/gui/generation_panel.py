"""The generation panel: many episodes from the selected demonstration, in the simulator.

The operator picks how many episodes and how far the scenes may differ (the part's shift and turn,
the destination moved or not); the generation runs on a thread of its own with its simulators in
worker processes (``runs.generation``), its progress comes back as signals: a bar, the rate and the
success so far. The kept episodes go to a folder of their own in the library's ``generated`` folder,
where ``handteach report`` and ``handteach export`` take them.
"""

from __future__ import annotations

import datetime as dt
import threading
from collections.abc import Callable
from pathlib import Path

from PySide6 import QtCore, QtWidgets

GENERATED_FOLDER = "generated"


class GenerationJob(QtCore.QObject):
    """One generation on a plain thread; its progress and its end come back as queued signals."""

    progress = QtCore.Signal(object)      # runs.generation.campaign.Progress
    finished = QtCore.Signal(object)      # GenerationSummary
    failed = QtCore.Signal(str)

    def __init__(self) -> None:
        super().__init__()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, config: object, sources: list[Path]) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, args=(config, sources), name="generation", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def shutdown(self, timeout_s: float = 20.0) -> None:
        """Stop and wait for the attempts under way (the window is closing)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def _run(self, config: object, sources: list[Path]) -> None:
        from handteach.runs.generation.campaign import run_generation
        from handteach.runs.generation.plan import GenerateConfig, GenerationError

        assert isinstance(config, GenerateConfig)
        try:
            summary = run_generation(config, sources, on_progress=self.progress.emit, stop=self._stop)
        except GenerationError as exc:
            self.failed.emit(str(exc))
            return
        except Exception as exc:   # the window says what went wrong; it does not end
            self.failed.emit(f"the generation failed: {type(exc).__name__}: {exc}")
            return
        self.finished.emit(summary)


class GenerationPanel(QtWidgets.QGroupBox):
    def __init__(self, library_folder: Callable[[], Path], parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Generate episodes", parent)
        self._library_folder = library_folder
        self._source: str | None = None
        layout = QtWidgets.QVBoxLayout(self)
        self.source_label = QtWidgets.QLabel("Select a demonstration to generate from.")
        self.source_label.setWordWrap(True)
        layout.addWidget(self.source_label)
        form = QtWidgets.QFormLayout()
        self.count_spin = QtWidgets.QSpinBox()
        self.count_spin.setRange(1, 10000)
        self.count_spin.setValue(20)
        self.noise_spin = QtWidgets.QDoubleSpinBox()
        self.noise_spin.setRange(0.0, 6.0)
        self.noise_spin.setSingleStep(0.5)
        self.noise_spin.setSuffix(" cm")
        self.noise_spin.setValue(6.0)
        self.yaw_spin = QtWidgets.QDoubleSpinBox()
        self.yaw_spin.setRange(0.0, 180.0)
        self.yaw_spin.setSingleStep(5.0)
        self.yaw_spin.setSuffix("°")
        self.yaw_spin.setValue(45.0)
        self.move_target_box = QtWidgets.QCheckBox("move the destination as well")
        self.move_target_box.setChecked(True)
        form.addRow("Episodes", self.count_spin)
        form.addRow("Part shifted by up to", self.noise_spin)
        form.addRow("Part turned by up to ±", self.yaw_spin)
        form.addRow(self.move_target_box)
        layout.addLayout(form)
        buttons = QtWidgets.QHBoxLayout()
        self.start_button = QtWidgets.QPushButton("Generate")
        self.stop_button = QtWidgets.QPushButton("Stop")
        for button in (self.start_button, self.stop_button):
            button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)   # Space stays the arm's STOP
            buttons.addWidget(button)
        layout.addLayout(buttons)
        self.progress_bar = QtWidgets.QProgressBar()
        self.progress_bar.setFormat("%v/%m kept")
        self.progress_bar.setRange(0, self.count_spin.value())
        self.progress_bar.setValue(0)
        self.count_spin.valueChanged.connect(
            lambda n: None if self.job.running else self.progress_bar.setRange(0, n))
        layout.addWidget(self.progress_bar)
        self.status_label = QtWidgets.QLabel("")
        self.status_label.setWordWrap(True)
        layout.addWidget(self.status_label)
        self.job = GenerationJob()
        self.job.progress.connect(self.on_progress)
        self.job.finished.connect(self.on_finished)
        self.job.failed.connect(self.on_failed)
        self.start_button.clicked.connect(self.start)
        self.stop_button.clicked.connect(self.job.stop)
        self.out_folder: Path | None = None
        self._set_running(False)

    def set_source(self, name: str) -> None:
        """The demonstration selected in the list ("" for none)."""
        self._source = name or None
        if not self.job.running:
            self.source_label.setText(f"From '{name}': new scenes in the simulator, the successes kept."
                                      if name else "Select a demonstration to generate from.")
        self._set_running(self.job.running)

    def start(self) -> None:
        from handteach.runs.generation.plan import GenerateConfig

        if self._source is None or self.job.running:
            return
        library = self._library_folder()
        stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        self.out_folder = library / GENERATED_FOLDER / f"{self._source}-{stamp}"
        config = GenerateConfig(count=self.count_spin.value(), out=self.out_folder,
                                placement_noise_m=self.noise_spin.value() / 100.0, yaw_noise_deg=self.yaw_spin.value(),
                                move_target=self.move_target_box.isChecked(), seed=int(dt.datetime.now().timestamp()))
        self.progress_bar.setRange(0, config.count)
        self.progress_bar.setValue(0)
        self.status_label.setStyleSheet("")
        self.status_label.setText("starting the simulators…")
        self._set_running(True)
        self.job.start(config, [library / f"{self._source}.mcap"])

    def on_progress(self, progress: object) -> None:
        from handteach.runs.generation.campaign import Progress

        assert isinstance(progress, Progress)
        self.progress_bar.setValue(progress.kept)
        failures = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in progress.failures.items())
        self.status_label.setText(f"{progress.attempts} tried, {100 * progress.success_rate:.0f} % kept, "
                                  f"{progress.episodes_per_minute:.1f} a minute"
                                  + (f"; failed: {failures}" if failures else ""))

    def on_finished(self, summary: object) -> None:
        from handteach.runs.generation.campaign import GenerationSummary

        assert isinstance(summary, GenerationSummary)
        self._set_running(False)
        p = summary.progress
        self.progress_bar.setValue(p.kept)
        ended = "done" if summary.complete else "stopped"
        self.status_label.setText(f"{ended}: {p.kept} of {p.requested} kept from {p.attempts} attempts "
                                  f"({100 * p.success_rate:.0f} %) in {summary.out}")

    def on_failed(self, message: str) -> None:
        self._set_running(False)
        self.status_label.setStyleSheet("color: #c62828;")
        self.status_label.setText(message)

    def _set_running(self, running: bool) -> None:
        self.start_button.setEnabled(not running and self._source is not None)
        self.stop_button.setEnabled(running)
        for widget in (self.count_spin, self.noise_spin, self.yaw_spin, self.move_target_box):
            widget.setEnabled(not running)
