"""The arm's driver dies or freezes while the master stays up: the arm is reported lost within a
second, the replay stops, live control holds, and a driver started again is picked up without
restarting anything. Joint states that come late hold the live loop."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import Master, RosSimProcess, publisher_pids, start_ros_sim, wait_until_reached

from handteach.devices.base import DeviceError
from handteach.devices.ros.device import RosDevice
from handteach.mapping.base import Mapping
from handteach.mapping.cartesian import CartesianMapping
from handteach.mapping.seed_b import SeedBMapping
from handteach.robot.profile import RobotProfile, load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.live import LiveController
from handteach.teach.playback import PlaybackEvent, PlaybackOptions, Player
from test_live_control import at, script_hand

pytestmark = pytest.mark.timeout(240)
LOST_WITHIN_S = 1.0          # the promise: the arm is reported lost within a second
ROS_PYTHON = "/usr/bin/python3"


def _driver_pid(master: Master, device: RosDevice) -> int:
    pids = publisher_pids(master, device.settings.topics["joint_states"])
    assert len(pids) == 1, f"one driver publishes the joint states, not {pids}"
    return pids[0]


def _fault(master: Master, device: RosDevice, fault: str) -> int:
    """SIGKILL the driver's node, or freeze it (it stays registered, publishing nothing)."""
    pid = _driver_pid(master, device)
    os.kill(pid, signal.SIGKILL if fault == "killed" else signal.SIGSTOP)
    return pid


def _recover(master: Master, robot: str, fault: str, pid: int, sims: list[RosSimProcess]) -> None:
    if fault == "killed":
        sims.append(start_ros_sim(master, robot, "--scene", "table"))   # a new driver, same topics
    else:
        os.kill(pid, signal.SIGCONT)


class _Cell:
    """A ROS arm (ros-sim, empty table) and a RosDevice on it, connected and at home; faults the
    arm's driver and brings it back; leaves nothing running (a frozen driver is woken first)."""

    def __init__(self, master: Master, robot: str) -> None:
        self.master, self.robot = master, robot
        self.profile = load_profile(robot)
        self.device = RosDevice(self.profile, master_uri=master.uri)
        self.sims: list[RosSimProcess] = []
        self.kind: str | None = None
        self.pid: int | None = None

    def __enter__(self) -> _Cell:
        self.sims.append(start_ros_sim(self.master, self.robot, "--scene", "table"))
        try:
            self.device.connect()
            assert self.device.move_to(self.profile.home_rad, 2.0, blocking=True).sent
        except BaseException:
            self.__exit__()
            raise
        return self

    def fault(self, kind: str) -> None:
        self.kind, self.pid = kind, _fault(self.master, self.device, kind)

    def recover(self) -> None:
        assert self.kind is not None and self.pid is not None
        _recover(self.master, self.robot, self.kind, self.pid, self.sims)

    def __exit__(self, *exc: object) -> None:
        if self.pid is not None and self.kind == "frozen":
            try:
                os.kill(self.pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        self.device.disconnect()
        for sim in self.sims:
            sim.stop()


def _wait_for(condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


def _sweep(profile: RobotProfile, start: np.ndarray, seed: int, steps: int = 80, dt_s: float = 0.1) -> Demonstration:
    """A smooth random motion from where the arm stands, within the limits (a 30 Hz-like recording)."""
    rng = np.random.default_rng(seed)
    amplitude = rng.uniform(0.15, 0.35, profile.dof)
    period_s = rng.uniform(3.0, 6.0, profile.dof)
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "2026-12-25T00:00:00Z"))
    for k in range(steps):
        t = k * dt_s
        q = start + amplitude * np.sin(2 * np.pi * t / period_s)
        demo.append(DemoStep(t, np.clip(q, profile.lower_rad + 0.05, profile.upper_rad - 0.05), False))
    return demo


@pytest.mark.parametrize("fault", ["killed", "frozen"])
@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_a_lost_driver_stops_the_replay_and_a_new_one_is_picked_up(robot: str, fault: str, ros_master: Master) -> None:
    with _Cell(ros_master, robot) as cell:
        profile, device = cell.profile, cell.device
        demo = _sweep(profile, device.state().q_rad, seed=len(robot) + len(fault))
        faulted: list[float] = []
        failed_at: list[float] = []

        def on_event(event: PlaybackEvent) -> None:
            if event.kind == "step" and event.step == 12 and not faulted:
                cell.fault(fault)
                faulted.append(time.monotonic())
            if event.kind == "failed":
                failed_at.append(time.monotonic())

        player = Player(device, options=PlaybackOptions(timing="recorded", preflight=False,
                                                        rehearse_on_real_arm=False))
        result = player.play(demo, on_event=on_event)
        assert faulted, "the replay never reached its steps"
        assert result.arm_lost and result.failed is not None, result.failed
        assert "lost the arm's driver" in result.failed, result.failed
        assert result.drift is None, "a lost driver is not the arm drifting"
        took_s = failed_at[0] - faulted[0]
        assert took_s < LOST_WITHIN_S, f"the replay went on {took_s:.2f} s after the driver was {fault}"
        state = device.state()
        assert not state.connected and "lost the arm's driver" in (state.error or "")
        with pytest.raises(DeviceError, match="lost the arm's driver"):
            device.move_to(profile.home_rad, 1.0, blocking=False)
        # the driver comes back (started again, or woken): the same device is connected again
        cell.recover()
        assert _wait_for(lambda: device.connected, 15.0), device.state().error
        time.sleep(0.5)
        here = device.state().q_rad
        time.sleep(0.5)
        assert np.max(np.abs(device.state().q_rad - here)) < 0.02, "the arm moved by itself once back"
        target = np.clip(profile.home_rad + 0.2, profile.lower_rad, profile.upper_rad)
        assert device.move_to(target, 1.5, blocking=True).sent
        assert wait_until_reached(device, target) < 5e-3


def _mapping_for(profile: RobotProfile) -> Mapping:
    return SeedBMapping(profile=profile) if profile.dof == 4 else CartesianMapping(profile, scene=None)


class _Hand:
    """Scripted hand frames at 30 Hz on a thread of their own, each stepped through the live loop."""

    def __init__(self, live: LiveController) -> None:
        self.live = live
        self.active = True
        self.statuses: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        k = 0
        t0 = time.monotonic()
        while not self._stop.is_set():
            t = time.monotonic() - t0
            # the hand sways slowly left and right: live control has something to follow
            hand = at(script_hand(center=(320.0 + 60.0 * np.sin(t), 200.0), prof=110.0, active=self.active),
                      time.monotonic(), k)
            self.statuses.append((time.monotonic(), self.live.step(hand).status))
            k += 1
            self._stop.wait(1.0 / 30.0)

    def __enter__(self) -> _Hand:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def since(self, t_s: float) -> list[str]:
        return [status for at_s, status in list(self.statuses) if at_s >= t_s]


@pytest.mark.parametrize("fault", ["killed", "frozen"])
@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_live_control_holds_while_the_driver_is_lost(robot: str, fault: str, ros_master: Master) -> None:
    with _Cell(ros_master, robot) as cell:
        profile, device = cell.profile, cell.device
        live = LiveController(device, _mapping_for(profile))
        with _Hand(live) as hand:
            time.sleep(2.0)
            assert "sent" in hand.since(0.0), hand.since(0.0)
            cell.fault(fault)
            faulted_s = time.monotonic()
            assert _wait_for(lambda: "arm_lost" in hand.since(faulted_s), 3.0), hand.since(faulted_s)
            lost_at_s = next(at for at, status in hand.statuses if at >= faulted_s and status == "arm_lost")
            assert lost_at_s - faulted_s < LOST_WITHIN_S
            sent_before = len(device.command_starts_s)
            time.sleep(1.0)
            assert set(hand.since(lost_at_s + 0.05)) == {"arm_lost"}, "every frame held while the arm was lost"
            assert len(device.command_starts_s) == sent_before, "a command left while the arm was lost"
            cell.recover()
            assert _wait_for(lambda: device.connected, 15.0), device.state().error
            # back, but the hand still in the pose does not take the arm: it has to let go and take it again
            back_s = time.monotonic()
            time.sleep(1.0)
            assert "sent" not in hand.since(back_s), hand.since(back_s)
            assert len(device.command_starts_s) == sent_before, "the arm was commanded before the hand took it again"
            hand.active = False
            time.sleep(0.5)
            hand.active = True
            retaken_s = time.monotonic()
            assert _wait_for(lambda: hand.since(retaken_s).count("sent") >= 10, 5.0), hand.since(retaken_s)


RELAY = """
import sys, threading, time
import rospy
from sensor_msgs.msg import JointState

source, target, delays = sys.argv[1], sys.argv[2], [float(v) for v in sys.argv[3].split(",")]
rospy.init_node("delaying_relay", anonymous=True, disable_signals=True)
out = rospy.Publisher(target, JointState, queue_size=1000)
phase = {"index": 0}

def forward(msg):
    threading.Timer(delays[phase["index"]], out.publish, args=(msg,)).start()

rospy.Subscriber(source, JointState, forward, queue_size=1000, tcp_nodelay=True)
print("relaying", flush=True)
for line in sys.stdin:          # each line: the next delay
    phase["index"] = min(phase["index"] + 1, len(delays) - 1)
    print("phase", phase["index"], flush=True)
"""


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_late_joint_states_hold_the_live_loop(robot: str, ros_master: Master, tmp_path: Path) -> None:
    profile = load_profile(robot)
    sims = [start_ros_sim(ros_master, robot, "--scene", "table")]
    device = RosDevice(profile, master_uri=ros_master.uri)
    source = device.settings.topics["joint_states"]
    relayed = "/delaying_relay/joint_states"
    script = tmp_path / "relay.py"
    script.write_text(RELAY)
    env = {k: v for k, v in ros_master.env.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    delays_s = [0.0, 0.05, 0.1, 0.2]
    relay = subprocess.Popen([ROS_PYTHON, str(script), source, relayed, ",".join(map(str, delays_s))],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert relay.stdout is not None and relay.stdin is not None
        assert relay.stdout.readline().strip() == "relaying"
        device.settings.topics["joint_states"] = relayed     # the agent hears the arm through the relay
        device.connect()
        assert device.move_to(profile.home_rad, 2.0, blocking=True).sent
        live = LiveController(device, _mapping_for(profile))
        with _Hand(live) as hand:
            time.sleep(2.0)
            assert hand.since(0.0).count("sent") > 20, hand.since(0.0)
            for delay_s in delays_s[1:]:
                relay.stdin.write("next\n")
                relay.stdin.flush()
                assert relay.stdout.readline().startswith("phase")
                changed_s = time.monotonic()
                time.sleep(1.5)
                # once the late states arrive (the delay, and a frame), not one command goes out
                settled = hand.since(changed_s + delay_s + 0.1)
                assert settled and "sent" not in settled, (delay_s, settled)
                assert "late_state" in settled
                assert device.state().late_s > 0.8 * delay_s
    finally:
        device.disconnect()
        relay.kill()
        relay.wait(5)
        for sim in sims:
            sim.stop()
