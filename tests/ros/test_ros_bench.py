"""The ``ros`` bench section: live commands over a real roscore reach the ROS arm and are timed."""

from __future__ import annotations

import argparse

import pytest
from ros_helpers import ROSCORE

pytestmark = [pytest.mark.timeout(180),
              pytest.mark.skipif(not ROSCORE.exists(), reason="ROS 1 is not installed (/usr/bin/roscore missing)")]


def test_ros_bench_section_times_every_command() -> None:
    from handteach.bench import ros

    result = ros.run(argparse.Namespace(quick=True))
    assert set(result) == {"px100", "panda"}
    for r in result.values():
        assert r["received"] == r["commands"] == 30   # every live command reached the driver's topic
        assert 0 < r["call_ms"]["p50"] <= r["call_ms"]["p99"]
        assert 0 < r["to_driver_ms"]["p50"] < 1000
    text = ros.table(result)
    assert "px100" in text and "call→driver" in text
