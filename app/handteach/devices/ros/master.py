"""A roscore for one run (parity, benchmarks): on a free port, with its own ROS_HOME, stopped by pid."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import tempfile
import time
import xmlrpc.client
from pathlib import Path
from typing import Any

from handteach.devices.base import DeviceError

ROSCORE = "/usr/bin/roscore"


class RosMaster:
    """A roscore started for one run on a free port, stopped by its process id."""

    def __init__(self) -> None:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        self.uri = f"http://127.0.0.1:{port}"
        self._home = tempfile.TemporaryDirectory(prefix="handteach-ros-")
        self._master_pid: int | None = None
        env = dict(os.environ, ROS_MASTER_URI=self.uri, ROS_HOSTNAME="127.0.0.1", ROS_HOME=self._home.name)
        for key in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV"):
            env.pop(key, None)
        if not Path(ROSCORE).is_file():
            raise DeviceError(f"no {ROSCORE}: install ROS 1 (Debian ros-core) or give a running master")
        self.process = subprocess.Popen([ROSCORE, "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            try:
                # roslaunch starts rosmaster in a session of its own: remember it to stop it
                answer: Any = xmlrpc.client.ServerProxy(self.uri).getPid("/handteach")
                self._master_pid = int(answer[2])
                return
            except OSError:
                time.sleep(0.1)
        self.stop()
        raise DeviceError(f"roscore on port {port} did not start within 30 s")

    def stop(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGINT)   # roscore's own shutdown: master and rosout
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait()
        if self._master_pid is not None:
            try:
                os.kill(self._master_pid, signal.SIGKILL)
            except ProcessLookupError:
                pass   # gone with roscore, as it should be
        self._home.cleanup()
