"""``handteach bench``'s ``vr`` section runs the emulated headset and reports its figures."""

from __future__ import annotations

import argparse

import pytest


def test_vr_bench_section_measures_the_page_and_the_server(chromium_path, monkeypatch: pytest.MonkeyPatch):
    from handteach.bench import vr as bench

    monkeypatch.setattr(bench, "QUICK_LIVE_S", 1.5)
    monkeypatch.setattr(bench, "CAPACITY_MESSAGES", 600)
    result = bench.run(argparse.Namespace(quick=True))
    live, capacity = result["live"], result["capacity"]
    assert live["messages_per_s"] > 30                      # an XR frame loop, not a trickle
    assert live["accepted"] >= live["page_sent"] - 2        # loopback loses nothing
    assert live["commands"] > 0.8 * live["accepted"] - live["dropped"]
    assert 0 < live["latency_ms"]["p50"] <= live["latency_ms"]["p99"]
    assert live["disconnect_to_hold_ms"] is not None       # the arm was held after the page left
    assert capacity["accepted"] == capacity["messages"] == 200
    assert capacity["messages_per_s"] > live["messages_per_s"]
    text = bench.table(result)
    assert "arrival→command" in text and "messages/s" in text
