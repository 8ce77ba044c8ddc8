"""The application's end of the agent process: start it, send orders, receive events.

One JSON object per line each way. Events arrive on a reader thread and go to a callback;
the link's ``lost`` message says why the agent ended (master gone, driver missing, …).
"""

from __future__ import annotations

import json
import os
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from handteach.devices.base import DeviceError
from handteach.devices.ros.settings import RosSettings, agent_path

Event = dict[str, Any]


def agent_environment(master_uri: str) -> dict[str, str]:
    """The agent process's environment: this one's, with the master, and without this project's Python."""
    env = dict(os.environ, ROS_MASTER_URI=master_uri, PYTHONUNBUFFERED="1")
    host = master_uri.removeprefix("http://").split(":")[0]
    if host in ("127.0.0.1", "localhost") and "ROS_HOSTNAME" not in env and "ROS_IP" not in env:
        env["ROS_HOSTNAME"] = "127.0.0.1"
    # the project's environment must not leak into the ROS Python
    for key in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV"):
        env.pop(key, None)
    return env


class AgentLink:
    def __init__(self, settings: RosSettings, role: str, arm_joints: tuple[str, ...],
                 on_event: Callable[[Event], None]) -> None:
        self.settings = settings
        self.role = role
        self.arm_joints = arm_joints
        self.on_event = on_event
        self._process: subprocess.Popen[str] | None = None
        self._write_lock = threading.Lock()
        self._ready = threading.Event()
        self._reader: threading.Thread | None = None
        self.error: str | None = None       # why the agent is not (or no longer) working

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.poll() is None and self.error is None

    def start(self, timeout_s: float | None = None) -> None:
        """Start the agent and wait until it is set up; DeviceError naming what is wrong otherwise."""
        python = self.settings.python
        if not Path(python).is_file():
            raise DeviceError(f"no ROS Python at {python}: install ROS 1 (python3-rospy) or set HANDTEACH_ROS_PYTHON")
        env = agent_environment(self.settings.master_uri)
        self.error = None
        self._ready.clear()
        self._process = subprocess.Popen(
            [python, str(agent_path())], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            text=True, bufsize=1, env=env, start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, name=f"ros-agent-{self.role}", daemon=True)
        self._reader.start()
        self.send(self.settings.agent_config(self.role, self.arm_joints))
        wait_s = timeout_s if timeout_s is not None else self.settings.setup_timeout_s * 3 + 5.0
        deadline = time.monotonic() + wait_s
        while not self._ready.wait(0.05):
            if self.error is not None or self._process.poll() is not None or time.monotonic() > deadline:
                self._reader.join(timeout=1.0)   # the agent's last words name the problem
                message = self.error or f"the ROS agent did not get ready within {wait_s:.0f} s"
                self.close()
                self.error = message
                raise DeviceError(message)

    def send(self, order: dict[str, Any]) -> None:
        process = self._process
        if process is None or process.stdin is None:
            raise DeviceError(self.error or "the ROS link is closed")
        line = json.dumps(order) + "\n"
        try:
            with self._write_lock:
                process.stdin.write(line)
                process.stdin.flush()
        except (BrokenPipeError, OSError, ValueError) as exc:
            raise DeviceError(self.error or f"the ROS agent has gone ({exc})") from None

    def close(self) -> None:
        process, self._process = self._process, None
        if process is None:
            return
        try:
            if process.stdin is not None:
                with self._write_lock:
                    process.stdin.write('{"op": "quit"}\n')
                    process.stdin.close()
        except (BrokenPipeError, OSError, ValueError):
            pass
        try:
            process.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=3.0)
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=2.0)

    def _read(self) -> None:
        process = self._process
        assert process is not None and process.stdout is not None
        for line in process.stdout:
            try:
                event = json.loads(line)
            except ValueError:
                continue   # rospy may print a stray line; only JSON is ours
            kind = event.get("ev")
            if kind == "ready":
                self._ready.set()
            elif kind in ("error", "lost"):
                self.error = str(event.get("message", "the ROS agent failed"))
            try:
                self.on_event(event)
            except Exception:
                pass   # a faulty consumer must not stop the reader
        if self.error is None and self._process is process:
            code = process.wait()
            self.error = f"the ROS agent ended (exit code {code})"
        self.on_event({"ev": "closed", "message": self.error})
