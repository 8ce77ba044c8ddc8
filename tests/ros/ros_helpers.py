"""A real ROS master (`roscore -p PORT` on a free port) and `handteach ros-sim` for the ROS tests."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
import xmlrpc.client
from dataclasses import dataclass
from pathlib import Path

ROSCORE = Path("/usr/bin/roscore")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Master:
    uri: str
    process: subprocess.Popen[bytes]
    env: dict[str, str]

    def pids(self) -> list[int]:
        """rosmaster's and rosout's process ids: roslaunch starts each in a session of its own."""
        found = []
        try:
            master = xmlrpc.client.ServerProxy(self.uri)
            found.append(int(master.getPid("/test")[2]))
            code, _, rosout_uri = master.lookupNode("/test", "/rosout")
            if code == 1:
                found.append(int(xmlrpc.client.ServerProxy(rosout_uri).getPid("/test")[2]))
        except OSError:
            pass
        return found

    def kill(self) -> None:
        """SIGKILL the master, rosout and roscore, as a crash would."""
        for pid in self.pids():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait(timeout=5)

    def stop(self) -> None:
        """A normal shutdown: roscore takes its master and rosout down with it."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGINT)
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()


def start_master(tmp_path: Path) -> Master:
    port = free_port()
    uri = f"http://127.0.0.1:{port}"
    home = tmp_path / f"ros_home_{port}"
    home.mkdir()
    env = dict(os.environ, ROS_MASTER_URI=uri, ROS_HOSTNAME="127.0.0.1", ROS_HOME=str(home))
    for key in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV"):
        env.pop(key, None)
    process = subprocess.Popen([str(ROSCORE), "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            xmlrpc.client.ServerProxy(uri).getPid("/test")
            return Master(uri, process, env)
        except OSError:
            time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)
    raise RuntimeError(f"roscore on port {port} did not come up")


@dataclass
class RosSimProcess:
    process: subprocess.Popen[str]

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def start_ros_sim(master: Master, robot: str, *extra: str) -> RosSimProcess:
    """`handteach ros-sim` as its own process; returns once it announces its topics."""
    import sys

    process = subprocess.Popen(
        [sys.executable, "-m", "handteach.cli", "ros-sim", "--robot", robot, "--ros-master", master.uri, *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ, ROS_MASTER_URI=master.uri),
    )
    assert process.stdout is not None
    line = process.stdout.readline()   # "ros-sim: <arm> on <uri> (<topics>)" once ready
    if not line.startswith("ros-sim:"):
        process.kill()
        _, err = process.communicate(timeout=10)
        raise RuntimeError(f"ros-sim did not start: {line!r} {err[-2000:]}")
    return RosSimProcess(process)



def wait_until_reached(device, target, tolerance_rad: float = 5e-3, timeout_s: float = 10.0) -> float:  # type: ignore[no-untyped-def]
    """Largest joint error once the arm is within tolerance of target, or at the timeout.

    A loaded machine slows the simulated ROS arm's clock: the arm arrives, only later.
    """
    import numpy as np

    deadline = time.monotonic() + timeout_s
    while True:
        error = float(np.max(np.abs(device.state().q_rad - np.asarray(target))))
        if error < tolerance_rad or time.monotonic() > deadline:
            return error
        time.sleep(0.05)


def publisher_pids(master: Master, topic: str) -> list[int]:
    """The process ids of the nodes publishing topic (the driver's own process, which may be a
    child of the command that started it)."""
    proxy = xmlrpc.client.ServerProxy(master.uri)
    _, _, (publishers, _, _) = proxy.getSystemState("/test")
    pids = []
    for name, nodes in publishers:
        if name != topic:
            continue
        for node in nodes:
            code, _, node_uri = proxy.lookupNode("/test", node)
            if code == 1:
                pids.append(int(xmlrpc.client.ServerProxy(node_uri).getPid("/test")[2]))
    return pids
