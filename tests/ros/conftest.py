"""A real ROS master for each test that needs one: `roscore -p PORT` on a free port."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
import xmlrpc.client
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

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

    def kill(self) -> None:
        """SIGKILL the master and its rosout, as a crash would."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait(timeout=5)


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


@pytest.fixture
def ros_master(tmp_path: Path) -> Iterator[Master]:
    if not ROSCORE.exists():
        pytest.skip("ROS 1 is not installed (/usr/bin/roscore missing; Debian package ros-core)")
    master = start_master(tmp_path)
    try:
        yield master
    finally:
        master.kill()
