"""A small strip chart of the live loop's per-stage latency, p50/p99 of the last 10 s.

It is fed one sample per command sent (stage durations from the control worker) and
repaints at most five times a second, with polylines made before the paint and thinned to
one point per 2 px: a slow stage shows without costing the GUI thread. Under the lines a
caption in two rows gives each stage's figures beside a swatch of its line's colour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pyqtgraph.functions import arrayToQPolygonF
from PySide6 import QtCore, QtGui, QtWidgets

from handteach.teach.latency import STAGES, LatencyWindow

_COLOURS = {"landmarks": "#1565c0", "mapping": "#2e7d32", "command": "#ef6c00", "state": "#6a1b9a"}
# four stages on one line are twice as wide as the strip's place in the window: two rows of two
CAPTION_COLUMNS = 2
# the first of these font sizes [pt] at which the whole caption fits is used (large figures
# need the smaller ones); only a caption that fits none is cut, with "…"
CAPTION_POINT_SIZES = (7.5, 7.0, 6.5)
SWATCH_PX = 7.0
SWATCH_GAP_PX = 3.0
COLUMN_GAP_PX = 8.0
MARGIN_PX = 2.0
NO_FIGURES_YET = "latency p50/p99: no commands yet"


@dataclass(frozen=True)
class CaptionPiece:
    """One piece of the caption as drawn: its text in ``box``, after a swatch of ``colour``."""

    text: str
    box: QtCore.QRectF
    colour: QtGui.QColor | None = None      # None: no swatch (the text before any figures)


class LatencyChart(QtWidgets.QWidget):
    def __init__(self, window_s: float = 10.0, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.window = LatencyWindow(window_s)
        self.setMinimumSize(220, 64)
        self._stage_help = "\n".join(f"{name}: {text}" for name, text in STAGES.items())
        self.setToolTip(self._stage_help)
        self._summary = ""
        self._lines: list[tuple[QtGui.QColor, QtGui.QPolygonF]] = []
        self._font = self.font()
        self._font.setPointSizeF(CAPTION_POINT_SIZES[0])
        self._caption: list[CaptionPiece] = []
        self._dirty = True        # the caption without figures yet is laid out on the first tick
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
        self._font, self._caption = self._lay_out_caption(figures)
        caption_top = min((piece.box.top() for piece in self._caption), default=self.height() - MARGIN_PX)
        peak_s = max([p99 for _, p99 in figures.values()] + [1e-3])
        rect = QtCore.QRectF(MARGIN_PX, MARGIN_PX, self.width() - 2 * MARGIN_PX, caption_top - 2 * MARGIN_PX)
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

    def caption(self) -> list[CaptionPiece]:
        """The caption's pieces as the next paint draws them."""
        return list(self._caption)

    def caption_font(self) -> QtGui.QFont:
        return QtGui.QFont(self._font)

    def _caption_texts(self, figures: dict[str, tuple[float, float]], unit_on_each: bool) -> list[str]:
        if not figures:
            return [NO_FIGURES_YET]
        texts = [f"{name} {p50 * 1000:.0f}/{p99 * 1000:.0f}" for name, (p50, p99) in figures.items()]
        if unit_on_each:
            return [f"{text} ms" for text in texts]
        return texts[:-1] + [f"{texts[-1]} ms"]      # the unit once, after the last figures

    def _lay_out_caption(self, figures: dict[str, tuple[float, float]]) -> tuple[QtGui.QFont, list[CaptionPiece]]:
        """The caption in rows of CAPTION_COLUMNS, its columns aligned, at the roomiest choice
        that fits the width: the unit after every figure, else once at the end; the largest font."""
        room = self.width() - 2 * MARGIN_PX
        font = QtGui.QFont(self.font())
        pieces: list[CaptionPiece] = []
        for point_size in CAPTION_POINT_SIZES:
            font.setPointSizeF(point_size)
            metrics = QtGui.QFontMetricsF(font)
            for unit_on_each in (True, False):
                texts = self._caption_texts(figures, unit_on_each)
                widths = [metrics.horizontalAdvance(text) for text in texts]
                pieces = self._place(texts, widths, metrics.height(), list(figures), room)
                if all(piece.box.right() <= MARGIN_PX + room + 1e-6 for piece in pieces):
                    return font, pieces
        # nothing fits: the smallest font, each piece cut to its column (the tooltip has them all)
        metrics = QtGui.QFontMetricsF(font)
        cut = [CaptionPiece(metrics.elidedText(p.text, QtCore.Qt.TextElideMode.ElideRight,
                                               max(MARGIN_PX + room - p.box.left(), 0.0)),
                            QtCore.QRectF(p.box.left(), p.box.top(),
                                          max(min(p.box.width(), MARGIN_PX + room - p.box.left()), 0.0),
                                          p.box.height()), p.colour)
               for p in pieces]
        return font, cut

    def _place(self, texts: list[str], widths: list[float], line_height: float, stages: list[str],
               room: float) -> list[CaptionPiece]:
        columns = CAPTION_COLUMNS if stages else 1
        rows = -(-len(texts) // columns)
        swatch = SWATCH_PX + SWATCH_GAP_PX if stages else 0.0
        column_widths = [max(widths[i] for i in range(c, len(texts), columns)) for c in range(columns)]
        top = self.height() - MARGIN_PX - rows * line_height
        pieces = []
        for i, text in enumerate(texts):
            row, column = divmod(i, columns)
            left = MARGIN_PX + sum(swatch + w + COLUMN_GAP_PX for w in column_widths[:column]) + swatch
            colour = QtGui.QColor(_COLOURS[stages[i]]) if stages else None
            pieces.append(CaptionPiece(text, QtCore.QRectF(left, top + row * line_height, widths[i], line_height),
                                       colour))
        return pieces

    def resizeEvent(self, event: QtGui.QResizeEvent) -> None:  # noqa: N802 (Qt's name)
        super().resizeEvent(event)
        self._dirty = True      # the caption and the lines are laid out for the width

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:  # noqa: N802 (Qt's name)
        painter = QtGui.QPainter(self)
        painter.fillRect(self.rect(), QtGui.QColor("#fafafa"))
        for colour, polygon in self._lines:
            pen = QtGui.QPen(colour)
            pen.setWidthF(1.2)
            painter.setPen(pen)
            painter.drawPolyline(polygon)
        painter.setFont(self._font)
        for piece in self._caption:
            if piece.colour is not None:
                swatch = QtCore.QRectF(piece.box.left() - SWATCH_GAP_PX - SWATCH_PX,
                                       piece.box.center().y() - SWATCH_PX / 2, SWATCH_PX, SWATCH_PX)
                painter.fillRect(swatch, piece.colour)
            painter.setPen(QtGui.QColor("#333"))
            painter.drawText(piece.box, int(QtCore.Qt.AlignmentFlag.AlignLeft | QtCore.Qt.AlignmentFlag.AlignVCenter
                                            | QtCore.Qt.TextFlag.TextDontClip), piece.text)
        painter.end()
