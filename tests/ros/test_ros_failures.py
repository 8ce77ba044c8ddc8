"""What goes wrong over ROS is a clear message: a lost master, wrong topics and types, limits."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import free_port, start_master, start_ros_sim, wait_until_reached

from handteach.devices.base import DeviceError
from handteach.devices.ros.device import RosDevice
from handteach.devices.ros.sim_arm import RosSimArm
from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, DemoStep
from handteach.teach.store import DemoWriter

pytestmark = pytest.mark.timeout(180)
ROS_PYTHON = "/usr/bin/python3"


def _demo_file(path: Path, robot: str, steps: int, seed: int) -> Path:
    profile = load_profile(robot)
    rng = np.random.default_rng(seed)
    writer = DemoWriter(path, DemoInfo(profile.name, profile.arm_joints, "test", "2026-12-16T00:00:00Z"))
    for i in range(steps):
        q = np.clip(profile.home_rad + rng.uniform(-0.5, 0.5, profile.dof), profile.lower_rad, profile.upper_rad)
        writer.add_step(DemoStep(0.5 * i, q, False))
    assert writer.close() is None
    return path


def test_master_killed_during_replay_then_a_new_master(ros_master, tmp_path: Path) -> None:
    demo = _demo_file(tmp_path / "long.mcap", "px100", steps=30, seed=3)
    sim = start_ros_sim(ros_master, "px100")
    try:
        play = subprocess.Popen(
            [sys.executable, "-m", "handteach.cli", "play", str(demo), "--device", "ros", "--ros-master",
             ros_master.uri, "--approach-time", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(4.0)   # connected, approached, into the steps
        assert play.poll() is None, play.communicate()
        ros_master.kill()
        killed = time.monotonic()
        _, err = play.communicate(timeout=15)
        took_s = time.monotonic() - killed
    finally:
        sim.stop()
    assert play.returncode != 0
    assert took_s < 5.0, f"play took {took_s:.1f} s to notice the lost master"
    assert f"lost the ROS master at {ros_master.uri}" in err
    assert "Traceback" not in err
    # a new master comes up: connecting again works
    master2 = start_master(tmp_path)
    sim2 = start_ros_sim(master2, "px100")
    try:
        device = RosDevice(load_profile("px100"), master_uri=master2.uri)
        device.connect()
        assert device.connected
        assert device.move_to(device.profile.home_rad, 1.0, blocking=True).sent
        assert wait_until_reached(device, device.profile.home_rad) < 5e-3
        device.disconnect()
    finally:
        sim2.stop()
        master2.kill()


def test_unreachable_master_is_named() -> None:
    uri = f"http://127.0.0.1:{free_port()}"
    device = RosDevice(load_profile("px100"), master_uri=uri)
    started = time.monotonic()
    with pytest.raises(DeviceError, match=f"no ROS master at {uri}"):
        device.connect()
    assert time.monotonic() - started < 10
    assert not device.connected


def test_bad_master_uri_and_robot_name() -> None:
    with pytest.raises(ValueError, match="'robot-pc' must look like http://HOST:PORT"):
        RosDevice(load_profile("px100"), master_uri="robot-pc")
    with pytest.raises(ValueError, match="robot name 'a/b'"):
        RosDevice(load_profile("px100"), robot_name="a/b")


def test_wrong_topic_names_the_topic(ros_master, ros_sim_factory) -> None:
    ros_sim_factory("px100")
    device = RosDevice(load_profile("px100"), master_uri=ros_master.uri, robot_name="px200")
    with pytest.raises(DeviceError, match="nobody subscribes /px200/commands/joint_group"):
        device.connect()


def _ros_script(master, code: str) -> subprocess.Popen[str]:
    env = dict(ros_master_env(master))
    return subprocess.Popen([ROS_PYTHON, "-c", textwrap.dedent(code)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def ros_master_env(master) -> dict[str, str]:
    return {k: v for k, v in master.env.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}


def test_state_topic_of_another_type(ros_master) -> None:
    fake = _ros_script(ros_master, """
        import rospy
        from std_msgs.msg import String
        rospy.init_node("fake_driver")
        pub = rospy.Publisher("/px100/joint_states", String, queue_size=1)
        print("up", flush=True)
        while not rospy.is_shutdown():
            pub.publish(String("hello")); rospy.sleep(0.01)
    """)
    try:
        assert fake.stdout is not None and fake.stdout.readline().strip() == "up"
        device = RosDevice(load_profile("px100"), master_uri=ros_master.uri)
        with pytest.raises(DeviceError, match="/px100/joint_states carries std_msgs/String, handteach expects "
                                              "sensor_msgs/JointState"):
            device.connect()
    finally:
        fake.kill()
        fake.wait()


def test_command_topic_of_another_type(ros_master) -> None:
    fake = _ros_script(ros_master, """
        import rospy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        rospy.init_node("xs_sdk")
        rospy.Subscriber("/px100/commands/joint_group", Float64MultiArray, lambda m: None)
        rospy.Subscriber("/px100/commands/joint_single", Float64MultiArray, lambda m: None)
        pub = rospy.Publisher("/px100/joint_states", JointState, queue_size=1)
        print("up", flush=True)
        while not rospy.is_shutdown():
            pub.publish(JointState(name=["waist", "shoulder", "elbow", "wrist_angle"], position=[0, -1.88, 1.5, 0.8]))
            rospy.sleep(0.01)
    """)
    try:
        assert fake.stdout is not None and fake.stdout.readline().strip() == "up"
        device = RosDevice(load_profile("px100"), master_uri=ros_master.uri)
        with pytest.raises(DeviceError, match="/px100/commands/joint_group carries std_msgs/Float64MultiArray, "
                                              "handteach expects interbotix_xs_msgs/JointGroupCommand"):
            device.connect()
    finally:
        fake.kill()
        fake.wait()


def test_no_ros_python_is_a_message(tmp_path: Path) -> None:
    device = RosDevice(load_profile("panda"), python=str(tmp_path / "no-python"))
    with pytest.raises(DeviceError, match="no ROS Python at"):
        device.connect()


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_out_of_limit_or_far_targets_never_reach_the_topic(robot: str, ros_master) -> None:
    profile = load_profile(robot)
    arm = RosSimArm(profile, master_uri=ros_master.uri)
    received: list[np.ndarray] = []
    forward = arm._on_event

    def spy(event: dict) -> None:   # everything that arrives on the command topics
        if event.get("ev") == "group":
            received.append(np.asarray(event["cmd"]))
        elif event.get("ev") == "trajectory":
            received.extend(np.asarray(p) for p in event["p"])
        forward(event)

    arm.link.on_event = spy
    arm.start()
    device = RosDevice(profile, master_uri=ros_master.uri)
    try:
        device.connect()
        rng = np.random.default_rng(5)
        span = profile.upper_rad - profile.lower_rad
        for _ in range(25):   # fuzz: far outside the limits, NaN, wrong length
            kind = rng.integers(3)
            if kind == 0:
                q = rng.uniform(profile.lower_rad - span, profile.upper_rad + span)
            elif kind == 1:
                q = profile.home_rad.copy()
                q[rng.integers(profile.dof)] = np.nan
            else:
                q = np.zeros(profile.dof + 1)
            report = device.move_to(q, float(rng.uniform(0.05, 0.5)), blocking=False)
            if kind != 0:
                assert not report.sent and report.refused_reason
            time.sleep(0.05)
        time.sleep(2.5)
        # the arm is held away from where it was told to be (an obstacle): a new trajectory would start
        # far from the measured state and is refused
        home = device.move_to(profile.home_rad, 3.0, blocking=False)
        assert home.sent, home.message()
        time.sleep(0.3)
        arm._handle = lambda event, now_s: None   # type: ignore[method-assign]  # the arm jams: it follows nothing
        now = arm.sim.state().q_rad
        arm.sim.set_joint_positions_now(now + np.where(now + 0.3 < profile.upper_rad, 0.3, -0.3))
        time.sleep(0.2)
        assert device._link is not None
        handed_over: list[dict] = []
        send = device._link.send
        device._link.send = lambda order: (handed_over.append(order), send(order))[1]  # type: ignore[method-assign]
        far = device.move_to(profile.lower_rad + 0.2, 0.5, blocking=False)
        assert not far.sent and "from the measured" in (far.refused_reason or "")
        assert not [o for o in handed_over if o["op"] == "trajectory"], "a refused trajectory left the device"
    finally:
        device.disconnect()
        arm.stop()
    assert received, "nothing was published at all"
    points = np.array(received)
    assert np.all(points >= profile.lower_rad - 1e-6) and np.all(points <= profile.upper_rad + 1e-6)
    assert not arm.refused


def test_record_and_play_commands_over_ros(ros_master, ros_sim_factory, tmp_path: Path) -> None:
    ros_sim_factory("px100")
    out = tmp_path / "taught.mcap"
    env = dict(os.environ, ROS_MASTER_URI=ros_master.uri)
    done = subprocess.run([sys.executable, "-m", "handteach.cli", "record", "--source", "demo", "--device", "ros",
                           "--duration", "4", "--out", str(out), "--json"], capture_output=True, text=True,
                          timeout=120, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    import json

    summary = json.loads(done.stdout)
    assert summary["steps"] > 10 and summary["commands"] > 10



@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_watchdog_holds_the_arm_when_the_application_goes_silent(robot: str, ros_master) -> None:
    profile = load_profile(robot)
    arm = RosSimArm(profile, master_uri=ros_master.uri)
    arm.start()
    device = RosDevice(profile, master_uri=ros_master.uri)
    try:
        device.connect()
        start = device.state().q_rad
        target = start + np.where(start + 0.8 < profile.upper_rad, 0.8, -0.8)
        assert device.move_to(target, 6.0, blocking=False).sent
        time.sleep(1.0)
        device._closing.set()   # the application hangs: no more orders, not even its heartbeat
        time.sleep(1.5)
        held = arm.sim.state().q_rad
        time.sleep(1.0)
        still = arm.sim.state().q_rad
    finally:
        device.disconnect()
        arm.stop()
    assert np.max(np.abs(still - held)) < 2e-3, "the arm kept moving after the orders stopped"
    travelled = np.max(np.abs(held - start))
    assert 0.01 < travelled < 0.8 * np.max(np.abs(target - start)), "the arm was not held part-way"
