"""The window's latency strip chart gets every stage from the live loop, "device state seen"
included: when the simulated arm's measured joints first showed each command."""

from __future__ import annotations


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
