"""``handteach bench --gui``: the gui section reports its keys from a real (short) run."""

from __future__ import annotations

import argparse

import pytest

pytest.importorskip("pytestqt")


def test_gui_section_measures_stalls_frames_and_memory(qtbot, monkeypatch) -> None:
    from gui_helpers import wait_threads_gone

    from handteach.bench import gui

    monkeypatch.setattr(gui, "QUICK_RUN_S", (1.5, 1.0))
    monkeypatch.setattr(gui, "VIDEO", "no-such-video.mp4")   # the demo hand only: keep the test short
    result = gui.run(argparse.Namespace(quick=True))
    assert set(result) >= {"stall_ms_p50", "stall_ms_p99", "frames_shown", "rss_mb"}
    assert result["frames_shown"] > 0
    assert 0.0 <= result["stall_ms_p50"] <= result["stall_ms_p99"]
    assert result["rss_mb"] > 50
    assert "stall" in gui.table(result)
    assert wait_threads_gone() == []
