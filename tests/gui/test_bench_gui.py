"""``handteach bench --gui``: the gui section reports its keys from a real (short) run."""

from __future__ import annotations

import argparse
import math

import pytest

pytest.importorskip("pytestqt")


def test_gui_section_measures_stalls_frames_and_memory(qtbot, monkeypatch) -> None:
    from gui_helpers import wait_threads_gone

    from handteach.bench import gui

    monkeypatch.setattr(gui, "QUICK_RUN_S", (1.5, 1.0))
    monkeypatch.setattr(gui, "VIDEO", "no-such-video.mp4")   # the demo hand only: keep the test short
    result = gui.run(argparse.Namespace(quick=True))
    assert set(result) >= {"stall_ms_p50", "stall_ms_p99", "frames_shown", "rss_mb"}
    for key in ("stall_ms_p50", "stall_ms_p99", "rss_mb"):
        assert math.isfinite(result[key]), key
    (demo,) = result["runs"]
    assert demo["source"] == "demo" and not demo["source_message"]
    # the demo hand runs at 30 fps for 1.5 s: the camera view shows about 45 frames (a wide band
    # for a loaded machine; more than 30 fps would mean frames drawn twice or a wrong clock)
    assert 0.2 * 45 <= result["frames_shown"] <= 1.4 * 45
    assert "stall" in gui.table(result)
    assert wait_threads_gone() == []
