"""A small strip chart of the live loop's per-stage latency, p50/p99 of the last 10 s.

It is fed one sample per command sent (stage durations from the control worker) and
repaints at most ten times a second, so a slow stage shows without costing the GUI thread.
"""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from handteach.teach.latency import STAGES, LatencyWindow

_COLOURS = {"landmarks": "#1565c0", "mapping": "#2e7d32", "command": "#ef6c00", "state": "#6a1b9a"}


class LatencyChart(QtWidgets.QWidget):
    def __init__(self, window_s: float = 10.0, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.window = LatencyWindow(window_s)
        self.setMinimumSize(220, 64)
        self.setToolTip("\n".join(f"{name}: {text}" for name, text in STAGES.items()))
        self._dirty = False
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(100)
        self._timer.timeout.connect(self._repaint_if_needed)
        self._timer.start()

    @QtCore.Slot(float, object)
    def add_sample(self, t_s: float, stages_s: object) -> None:
        if isinstance(stages_s, dict) and stages_s:
            self.window.add(t_s, {str(k): float(v) for k, v in stages_s.items()})
            self._dirty = True

    def summary(self) -> str:
        figures = self.window.figures()
        return "  ".join(f"{name} {f.p50_s * 1000:.0f}/{f.p99_s * 1000:.0f} ms" for name, f in figures.items())

    def _repaint_if_needed(self) -> None:
        if self._dirty:
            self._dirty = False
            self.update()

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:  # noqa: N802 (Qt's name)
        painter = QtGui.QPainter(self)
        painter.setRenderHint(QtGui.QPainter.RenderHint.Antialiasing)
        rect = self.rect().adjusted(2, 2, -2, -16)
        painter.fillRect(self.rect(), QtGui.QColor("#fafafa"))
        figures = self.window.figures()
        peak_s = max([f.p99_s for f in figures.values()] + [1e-3])
        for name in STAGES:
            times, values = self.window.series(name)
            if times.size < 2:
                continue
            t_end = float(times[-1])
            pen = QtGui.QPen(QtGui.QColor(_COLOURS[name]))
            pen.setWidthF(1.2)
            painter.setPen(pen)
            points = [QtCore.QPointF(rect.left() + rect.width() * (1 - (t_end - t) / self.window.window_s),
                                     rect.bottom() - rect.height() * min(v / peak_s, 1.0))
                      for t, v in zip(times, values, strict=True)]
            painter.drawPolyline(QtGui.QPolygonF(points))
        painter.setPen(QtGui.QColor("#333"))
        font = painter.font()
        font.setPointSizeF(7.5)
        painter.setFont(font)
        text = self.summary() or "latency p50/p99: no commands yet"
        painter.drawText(QtCore.QRectF(2, self.height() - 15, self.width() - 4, 14),
                         int(QtCore.Qt.AlignmentFlag.AlignLeft), text)
        painter.end()
