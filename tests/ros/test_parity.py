"""Sim/ROS parity: the same demonstration on the sim directly and over a real roscore."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from ros_helpers import ROSCORE

pytestmark = [pytest.mark.timeout(240),
              pytest.mark.skipif(not ROSCORE.exists(), reason="ROS 1 is not installed (/usr/bin/roscore missing)")]


@pytest.mark.parametrize(("robot", "seed"), [("px100", 7), ("panda", 8)])
def test_parity_within_the_goal(robot: str, seed: int) -> None:
    # the command starts its own roscore and ROS arm; random poses from the seed
    done = subprocess.run([sys.executable, "-m", "handteach.cli", "parity", "--robot", robot, "--seed", str(seed),
                           "--json"], capture_output=True, text=True, timeout=200)
    assert done.stdout, done.stderr[-2000:]
    result = json.loads(done.stdout)
    print(result)
    assert result["samples"] > 300
    assert result["rms_rad"] <= 1e-3
    assert result["gripper_events_match"] and result["ros_gripper_events"] == ["close", "open"]
    assert done.returncode == 0
