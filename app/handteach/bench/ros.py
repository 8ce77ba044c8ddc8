"""``handteach bench --only ros``: live commands over a real roscore to the simulated ROS arm.

Per arm: how long a ``move_to`` call takes (what the live loop waits), how long a command takes
to reach the arm's driver (call → the ROS arm's subscriber), and how old a JointState is when
the application has it. Skipped, saying why, where ROS 1 is not installed.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

ROBOTS = ("px100", "panda")


def _percentiles_ms(values_s: list[float]) -> dict[str, float | None]:
    if not values_s:
        return {"p50": None, "p99": None}
    a = np.asarray(values_s) * 1000.0
    return {"p50": round(float(np.percentile(a, 50)), 2), "p99": round(float(np.percentile(a, 99)), 2)}


def _one_arm(robot: str, commands: int) -> dict[str, Any]:
    from handteach.devices.ros.device import RosDevice
    from handteach.devices.ros.master import RosMaster
    from handteach.devices.ros.sim_arm import RosSimArm
    from handteach.robot.profile import load_profile

    profile = load_profile(robot)
    master = RosMaster()
    try:
        arm = RosSimArm(profile, master_uri=master.uri)
        arm.start()
        device = RosDevice(profile, master_uri=master.uri)
        ages: list[float] = []
        calls: list[float] = []
        sent_at: list[float] = []
        try:
            device.connect()
            rng = np.random.default_rng(0)
            q = device.state().q_rad.copy()
            for _ in range(commands):   # the live loop's pattern: 30 Hz, 0.3 s moves, small steps
                q = np.clip(q + rng.uniform(-0.02, 0.02, profile.dof), profile.lower_rad + 0.1,
                            profile.upper_rad - 0.1)
                t0 = time.time()
                device.move_to(q, 0.3, blocking=False)
                calls.append(time.time() - t0)
                sent_at.append(t0)
                with device._lock:
                    ages.append(device._recv_s - device._stamp_s)
                time.sleep(1.0 / 30.0)
            time.sleep(0.3)
            received = list(arm.received_s)
        finally:
            device.disconnect()
            arm.stop()
    finally:
        master.stop()
    arrivals = [r - s for s, r in zip(sent_at, received, strict=False)]
    return {"commands": commands, "received": len(received), "call_ms": _percentiles_ms(calls),
            "to_driver_ms": _percentiles_ms(arrivals), "state_age_ms": _percentiles_ms(ages)}


def run(args: argparse.Namespace) -> dict[str, Any]:
    from handteach.devices.ros.master import ROSCORE

    if not Path(ROSCORE).is_file():
        return {"skipped": f"ROS 1 is not installed ({ROSCORE} missing)"}
    commands = 30 if getattr(args, "quick", False) else 150
    return {robot: _one_arm(robot, commands) for robot in ROBOTS}


def table(result: dict[str, Any]) -> str:
    if "skipped" in result:
        return f"skipped: {result['skipped']}"
    lines = ["arm     commands  received  move_to call p50/p99 ms  call→driver p50/p99 ms  state age p50/p99 ms"]
    for robot, r in result.items():
        lines.append(f"{robot:<7} {r['commands']:>8}  {r['received']:>8}  "
                     f"{r['call_ms']['p50']:>11} / {r['call_ms']['p99']:<9}  "
                     f"{r['to_driver_ms']['p50']:>10} / {r['to_driver_ms']['p99']:<9}  "
                     f"{r['state_age_ms']['p50']:>8} / {r['state_age_ms']['p99']}")
    return "\n".join(lines)
