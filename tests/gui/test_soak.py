"""A short soak of the window (two one-minute cycles, the second taught from an emulated VR
headset in headless Chromium): its bookkeeping holds — each cycle recorded a whole demonstration
that replayed in a loop, threads and open files came back to their count after the first (the
warm-up), no error was logged —
and its figures are there for the long run's note (``handteach soak --minutes 30 --gui``)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("pytestqt")

from gui_helpers import wait_threads_gone  # noqa: E402

from handteach.bench.soak import SoakConfig, goals_met, soak, table  # noqa: E402

KEYS = ("minutes", "rss_mb_start", "rss_mb_peak", "rss_growth_mb_per_h", "threads_start", "threads_end",
        "fds_start", "fds_end", "stall_ms_max", "recordings", "recordings_complete", "replays", "replays_ok",
        "errors")

pytestmark = pytest.mark.timeout(600)


def test_a_short_soak_keeps_its_books(qapp) -> None:
    result = soak(SoakConfig(minutes=2.0, vr_every=2))
    assert set(KEYS) <= set(result)
    json.dumps(result)                                  # --json prints it as it is
    assert result["cycles"] == 2 and result["vr_cycles"] == 1, result["per_cycle"]
    assert result["errors"] == 0, result["error_messages"]
    assert result["recordings"] == result["recordings_complete"] == 2, result["recording_checks"]
    assert all(check["steps"] > 100 for check in result["recording_checks"]), result["recording_checks"]
    assert result["replays"] >= 2 and result["replays_ok"] == result["replays"], result["per_cycle"]
    assert all(cycle["replay_cycles"] >= 1 for cycle in result["per_cycle"]), result["per_cycle"]
    # after the warm-up cycle, the VR cycle's server, page and browser driver leave nothing behind
    vr = result["per_cycle"][1]
    assert vr["threads"] == result["threads_start"], (result["threads_added"], result["threads_gone"])
    assert vr["fds"] == result["fds_start"], (result["files_added"], result["files_gone"])
    assert 0 < result["rss_mb_start"] <= result["rss_mb_peak"]
    assert result["rss_growth_mb_per_h"] is not None
    assert 0 < result["stall_ms_max"] < 5000
    met = goals_met(result)
    assert met["threads_back"] and met["fds_back"] and met["recordings_complete"] and met["no_errors"]
    assert "longest GUI stall" in table(result)
    assert wait_threads_gone() == []
