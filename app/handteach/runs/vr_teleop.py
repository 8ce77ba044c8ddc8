"""A headless VR teleoperation run: headset page → server → live loop → simulated arm.

The same pipeline ``handteach teleop --source vr`` runs, kept open so that a benchmark or a
test can watch it while it goes: every command sent (with its latency from the message's
arrival), every hold and when it happened.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from handteach.devices.base import Device
from handteach.mapping.seed_b import SeedBMapping
from handteach.robot.profile import load_profile
from handteach.teach.live import CommandEvent, LiveController
from handteach.tracking.mediapipe_tracker import TrackerThread, TrackResult
from handteach.tracking.vr_source import VrSource

WATCHDOG_PERIOD_S = 0.01


@dataclass
class RunLog:
    commands: list[CommandEvent] = field(default_factory=list)
    hold_times_s: list[float] = field(default_factory=list)     # time.monotonic() of each device.stop()
    lock: threading.Lock = field(default_factory=threading.Lock)

    def commands_since(self, t_s: float) -> list[CommandEvent]:
        with self.lock:
            return [c for c in self.commands if c.sent_time_s >= t_s]


class _StopLogger:
    """Wraps a device's stop() to note when the arm was told to hold."""

    def __init__(self, device: Device, log: RunLog) -> None:
        self._stop = device.stop
        self._log = log

    def __call__(self) -> None:
        with self._log.lock:
            self._log.hold_times_s.append(time.monotonic())
        self._stop()


class VrTeleopRun:
    def __init__(self, port: int = 0, robot: str = "px100", device: Device | None = None) -> None:
        self.profile = load_profile(robot)
        if device is None:
            from handteach.devices.sim import SimDevice

            device = SimDevice(self.profile, realtime=True)
        self.device = device
        self.source = VrSource(port)
        self.log = RunLog()
        self.controller: LiveController | None = None
        self.thread: TrackerThread | None = None
        self._watchdog: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def url(self) -> str:
        return self.source.url

    def start(self) -> None:
        self.device.connect()
        self.device.stop = _StopLogger(self.device, self.log)  # type: ignore[method-assign]
        self.source.open()
        controller = LiveController(self.device, SeedBMapping(profile=self.profile))
        controller.add_observer(self._on_command)
        self.controller = controller

        def on_result(result: TrackResult) -> None:
            controller.step(result.observation)

        self.thread = TrackerThread(self.source, on_result=on_result)
        self.thread.start()
        self._watchdog = threading.Thread(target=self._watch, name="handteach-vr-watchdog", daemon=True)
        self._watchdog.start()

    def _on_command(self, event: CommandEvent) -> None:
        with self.log.lock:
            self.log.commands.append(event)

    def _watch(self) -> None:
        # what run_tracker's tick does for the commands: hold when messages stop coming
        while not self._stop.wait(WATCHDOG_PERIOD_S):
            if self.controller is not None:
                self.controller.watchdog()

    def q_rad(self) -> np.ndarray:
        return np.asarray(self.device.state().q_rad, dtype=float)

    def gripper_width_m(self) -> float:
        return float(self.device.state().gripper_width_m)

    def stats(self) -> dict[str, Any]:
        s = self.source.server.stats
        live = self.controller.stats if self.controller is not None else None
        return {"accepted": s.accepted, "invalid": s.invalid, "detected": s.detected, "dropped": s.dropped,
                "connections": s.connections, "connected": s.connected,
                "commands": live.commands if live else 0, "holds": live.holds if live else 0}

    def stop(self) -> None:
        self._stop.set()
        if self._watchdog is not None:
            self._watchdog.join(2.0)
        if self.thread is not None:
            self.thread.stop()
        if self.controller is not None:
            self.controller.hold()
        self.source.close()
        self.device.disconnect()

    def __enter__(self) -> VrTeleopRun:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
