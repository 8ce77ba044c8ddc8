"""The window's latency strip chart gets every stage from the live loop, "device state seen"
included: when the simulated arm's measured joints first showed each command."""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtGui

from handteach.gui.latency_chart import SWATCH_GAP_PX, SWATCH_PX
from handteach.teach.latency import STAGES, LatencyWindow


def test_the_strip_chart_shows_when_the_arm_showed_the_command(main_window, qtbot) -> None:
    w = main_window
    w.start_source("demo")
    # the demo hand comes up after a one-second fist; then the arm follows it (on a busy machine
    # the first fist may pass before the loop has seen it: the act's closing fist arms it then)
    qtbot.waitUntil(lambda: w._control.control_active, timeout=40000)
    chart = w.latency_chart
    qtbot.waitUntil(lambda: chart.window.figures().get("state") is not None
                    and chart.window.figures()["state"].samples >= 10, timeout=15000)
    w.stop_source()
    figures = chart.window.figures()
    assert set(figures) == {"landmarks", "mapping", "command", "state"}
    # the arm answers later than its command call returns: the joints take time to show it
    assert figures["state"].p50_s > figures["command"].p50_s
    assert figures["state"].p50_s > 0.01
    assert "state" in chart.summary()


def _caption_problems(chart) -> list[str]:
    """What of the chart's caption is not shown whole: a stage or figure missing, a piece cut,
    outside the chart, over another piece, or not painted where it is laid out."""
    pieces = chart.caption()
    metrics = QtGui.QFontMetricsF(chart.caption_font())
    bounds = QtCore.QRectF(chart.rect())
    image = chart.grab().toImage()
    problems = []
    figures = chart.window.figures()
    for name, f in figures.items():
        shown = [p.text for p in pieces if p.text.startswith(f"{name} ")]
        if not shown or f"{f.p50_s * 1000:.0f}/{f.p99_s * 1000:.0f}" not in shown[0]:
            problems.append(f"{name}: figures not shown ({shown})")
    for i, piece in enumerate(pieces):
        swatch_left = piece.box.left() - (SWATCH_PX + SWATCH_GAP_PX if piece.colour is not None else 0.0)
        if "…" in piece.text or metrics.horizontalAdvance(piece.text) > piece.box.width() + 0.5:
            problems.append(f"{piece.text!r} cut")
        if swatch_left < 0 or not bounds.contains(piece.box):
            problems.append(f"{piece.text!r} outside the chart")
        if any(piece.box.intersects(other.box) for other in pieces[i + 1:]):
            problems.append(f"{piece.text!r} over another piece")
        box = piece.box.toRect()
        dark = sum(image.pixelColor(x, y).lightness() < 128
                   for x in range(box.left(), box.right()) for y in range(box.top(), box.bottom()))
        if dark < 10:
            problems.append(f"{piece.text!r} not painted")
    return problems


def test_the_strip_charts_caption_shows_every_stage_whole_at_the_windows_sizes(main_window, qtbot) -> None:
    w = main_window
    chart = w.latency_chart
    rng = np.random.default_rng(4)
    minimum = w.minimumSizeHint()
    for size in [(1400, 860), (minimum.width(), minimum.height())]:
        w.resize(*size)
        qtbot.wait(100)
        # figures of one, two and three digits in ms
        for scale_s in (0.004, 0.04, 0.4):
            chart.window = LatencyWindow(chart.window.window_s)
            for k in range(120):
                chart.add_sample(k / 30.0, {name: float(rng.uniform(0.3, 2.4) * scale_s) for name in STAGES})
            # laid out with the tooltip, a few times a second
            qtbot.waitUntil(lambda: chart.summary() in chart.toolTip(), timeout=2000)
            problems = _caption_problems(chart)
            assert not problems, f"at {w.size().toTuple()}, figures around {scale_s * 1000:.0f} ms: {problems}"
