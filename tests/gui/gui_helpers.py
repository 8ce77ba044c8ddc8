"""Helpers shared by the GUI tests."""

from __future__ import annotations

import threading
import time

import numpy as np

# every worker thread the window can start, by name
WORKER_THREADS = ("sim-physics", "handteach-source", "handteach-capture", "handteach-tracker", "teach-playback",
                  "device-stop", "demo-writer", "camera-")


def live_worker_threads() -> list[str]:
    return [t.name for t in threading.enumerate() if t.is_alive() and t.name.startswith(WORKER_THREADS)]


def wait_threads_gone(timeout_s: float = 3.0) -> list[str]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not live_worker_threads():
            return []
        time.sleep(0.02)
    return live_worker_threads()


def arm_q(window) -> np.ndarray:
    return np.asarray(window.device_worker.device.state().q_rad)
