"""A small strip chart of the live loop's per-stage latency, p50/p99 of the last 10 s.

It is fed one sample per command sent (stage durations from the control worker) and
repaints at most five times a second, with polylines made before the paint and thinned to
one point per 2 px: a slow stage shows without costing the GUI thread.
"""

from __future__ import annotations

import numpy as np
from pyqtgraph.functions import arrayToQPolygonF
from PySide6 import QtCore, QtGui, QtWidgets

from handteach.teach.latency import STAGES, LatencyWindow

_COLOURS = {"landmarks": "#1565c0", "mapping": "#2e7d32", "command": "#ef6c00", "state": "#6a1b9a"}


class LatencyChart(QtWidgets.QWidget):
    def __init__(self, window_s: float = 10.0, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.window = LatencyWindow(window_s)
        self.setMinimumSize(220, 64)
        self._stage_help = "\n".join(f"{name}: {text}" for name, text in STAGES.items())
        self.setToolTip(self._stage_help)
        self._dirty = False
        self._summary = ""
        self._lines: list[tuple[QtGui.QColor, QtGui.QPolygonF]] = []
        self._font = self.font()
        self._font.setPointSizeF(7.5)
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(200)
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
        """Figures and polylines are made here, a few times a second; a paint only draws them."""
        if not self._dirty:
            return
        self._dirty = False
        series = {name: self.window.series(name) for name in STAGES}
        figures = {name: tuple(np.percentile(v, [50, 99]).tolist()) for name, (_, v) in series.items() if v.size}
        self._summary = "  ".join(f"{name} {p50 * 1000:.0f}/{p99 * 1000:.0f} ms"
                                  for name, (p50, p99) in figures.items())
        self.setToolTip(f"p50/p99 of the last {self.window.window_s:.0f} s: {self._summary}\n\n{self._stage_help}"
                        if self._summary else self._stage_help)
        peak_s = max([p99 for _, p99 in figures.values()] + [1e-3])
        rect = QtCore.QRectF(self.rect().adjusted(2, 2, -2, -16))
        max_points = max(int(rect.width() / 2), 2)   # a point every 2 px is all a line can show
        self._lines = []
        for name, (times, values) in series.items():
            if times.size < 2:
                continue
            step = max(int(np.ceil(times.size / max_points)), 1)
            times, values = times[::step], values[::step]
            xs = rect.left() + rect.width() * (1.0 - (times[-1] - times) / self.window.window_s)
            ys = rect.bottom() - rect.height() * np.minimum(values / peak_s, 1.0)
            # the points written into the polygon's memory at once: a QPointF per point made
            # this slot take 5 ms (20 ms at p99) on the GUI thread, each call a chance to wait
            # for the interpreter
            self._lines.append((QtGui.QColor(_COLOURS[name]), arrayToQPolygonF(xs, ys)))
        self.update()

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:  # noqa: N802 (Qt's name)
        painter = QtGui.QPainter(self)
        painter.fillRect(self.rect(), QtGui.QColor("#fafafa"))
        for colour, polygon in self._lines:
            pen = QtGui.QPen(colour)
            pen.setWidthF(1.2)
            painter.setPen(pen)
            painter.drawPolyline(polygon)
        painter.setPen(QtGui.QColor("#333"))
        painter.setFont(self._font)
        # four stages rarely fit the chart's width: cut with "…", the tooltip has them all
        text = painter.fontMetrics().elidedText(self._summary or "latency p50/p99: no commands yet",
                                                QtCore.Qt.TextElideMode.ElideRight, self.width() - 4)
        painter.drawText(QtCore.QRectF(2, self.height() - 15, self.width() - 4, 14),
                         int(QtCore.Qt.AlignmentFlag.AlignLeft), text)
        painter.end()
