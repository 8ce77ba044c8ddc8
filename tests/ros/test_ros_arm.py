"""Both arms over a real roscore: connect, stream, record, replay, disconnect; what ROS tools see."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import wait_until_reached

from handteach.devices.ros.device import RosDevice
from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, DemoStep
from handteach.teach.store import DemoWriter, read_demonstration

pytestmark = pytest.mark.timeout(180)


def _stream(device: RosDevice, rng: np.random.Generator, n: int = 30, rate_hz: float = 30.0) -> np.ndarray:
    """Live commands as the live loop sends them: small random steps, 0.3 s each, non-blocking."""
    p = device.profile
    q = device.state().q_rad.copy()
    for _ in range(n):
        q = np.clip(q + rng.uniform(-0.03, 0.03, p.dof), p.lower_rad + 0.1, p.upper_rad - 0.1)
        report = device.move_to(q, 0.3, blocking=False)
        assert report.sent, report.message()
        time.sleep(1.0 / rate_hz)
    return q


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_connect_stream_record_replay_disconnect(robot: str, ros_master, ros_sim_factory, tmp_path: Path) -> None:
    ros_sim_factory(robot)
    profile = load_profile(robot)
    rng = np.random.default_rng(11)
    device = RosDevice(profile, master_uri=ros_master.uri)
    device.connect()
    try:
        assert device.connected
        np.testing.assert_allclose(device.state().q_rad, profile.sleep_rad, atol=2e-3)
        last = _stream(device, rng)
        # the arm over ROS reached the last streamed target
        assert wait_until_reached(device, last) < 5e-3
        # record: the measured poses of a few blocking moves, with a grasp in the middle
        out = tmp_path / f"{robot}_ros.mcap"
        info = DemoInfo(profile.name, profile.arm_joints, "test", "2026-12-16T00:00:00Z", source="ros")
        writer = DemoWriter(out, info)
        t0 = time.monotonic()
        poses = []
        for i in range(4):
            target = np.clip(profile.home_rad + rng.uniform(-0.3, 0.3, profile.dof),
                             profile.lower_rad + 0.1, profile.upper_rad - 0.1)
            assert device.move_to(target, 0.8, blocking=True).sent
            q = device.state().q_rad
            poses.append(q)
            writer.add_step(DemoStep(time.monotonic() - t0, q, i in (1, 2)))
        assert writer.close() is None
    finally:
        device.disconnect()
    assert not device.connected
    demo = read_demonstration(out)
    assert len(demo.steps) == 4
    # replay it through the command a user runs, over the same ROS arm
    done = subprocess.run(
        [sys.executable, "-m", "handteach.cli", "play", str(out), "--device", "ros", "--ros-master", ros_master.uri,
         "--approach-time", "2", "--step-time", "0.8", "--json"],
        capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    import json

    result = json.loads(done.stdout)
    assert result["ok"] and result["cycles_done"] == 1
    # judged when the last step's time has run out on the wall clock: the arm is there or nearly
    np.testing.assert_allclose(result["final_q_rad"], poses[-1], atol=2e-2)


def test_rostopic_sees_standard_joint_states(ros_master, ros_sim_factory) -> None:
    ros_sim_factory("px100", "--robot-name", "arm7")
    env = ros_master.env
    kind = subprocess.run(["rostopic", "type", "/arm7/joint_states"], env=env, capture_output=True, text=True,
                          timeout=30)
    assert kind.stdout.strip() == "sensor_msgs/JointState", kind.stderr
    echo = subprocess.run(["rostopic", "echo", "-n", "1", "/arm7/joint_states"], env=env, capture_output=True,
                          text=True, timeout=30)
    assert echo.returncode == 0, echo.stderr
    for joint in ("waist", "shoulder", "elbow", "wrist_angle", "gripper", "left_finger", "right_finger"):
        assert joint in echo.stdout
