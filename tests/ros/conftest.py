"""Fixtures: a real ROS master for each test that needs one, and ROS arms on it."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from ros_helpers import ROSCORE, Master, RosSimProcess, start_master, start_ros_sim


@pytest.fixture
def ros_master(tmp_path: Path) -> Iterator[Master]:
    if not ROSCORE.exists():
        pytest.skip("ROS 1 is not installed (/usr/bin/roscore missing; Debian package ros-core)")
    master = start_master(tmp_path)
    try:
        yield master
    finally:
        master.stop()


@pytest.fixture
def ros_sim_factory(ros_master: Master) -> Iterator[Callable[..., RosSimProcess]]:
    started: list[RosSimProcess] = []

    def start(robot: str, *extra: str) -> RosSimProcess:
        sim = start_ros_sim(ros_master, robot, *extra)
        started.append(sim)
        return sim

    yield start
    for sim in started:
        sim.stop()
