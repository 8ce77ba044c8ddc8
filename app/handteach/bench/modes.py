"""Benchmark ``modes``: what the grasp mode machine adds to each control step.

The machine runs in the live loop once per command, so its cost comes on top of the QP. For
each arm in its validation scene, ``ModeMachine.update`` is timed in APPROACH (F(q) and the
obstacles following the sensed objects) and in TRANSPORT (the slip check against the fixed
grasp), without a sensor (a real arm) and with the PyBullet arm as the sensor.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

CASES = (("px100", "seed_b"), ("panda", "seed_b_panda"))


def _time_updates(machine: Any, q_rad: np.ndarray, pinch: bool, n: int, t0_s: float) -> list[float]:
    times_s = []
    for i in range(n):
        start = time.perf_counter()
        machine.update(q_rad, pinch, t0_s + i / 30.0)
        times_s.append(time.perf_counter() - start)
    return times_s


def _grasp_pose(profile: Any, scene: Any, model: Any, retargeter: Any) -> np.ndarray:
    """Joints with the open fingers around the cube: Seed B's grasp pose for the PX100, the
    QP's answer for a top-down grasp on arms with a full pose."""
    from handteach.robot.pick_place import pick_and_place_targets

    if profile.dof == 4:
        return np.asarray(pick_and_place_targets(profile, scene)[1].q_rad, dtype=float)
    retargeter.reset(np.asarray(profile.home_rad, dtype=float))
    T = model.frame_pose(np.asarray(profile.home_rad, dtype=float))
    T[:3, 3] = scene.get("cube").position_m
    retargeter.set_target(T)
    for _ in range(200):
        retargeter.step()
    return np.asarray(retargeter.q_rad, dtype=float).copy()


def _case(robot: str, scene_name: str, sensed: bool, n: int) -> dict[str, Any]:
    from handteach.devices.sim import SimDevice
    from handteach.mapping.retarget.retargeter import RetargetConfig, Retargeter
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.teach.modes import Mode, ModeMachine

    profile, scene = load_profile(robot), load_scene(scene_name)
    model = RobotModel(profile)
    retargeter = Retargeter(model, scene, RetargetConfig(gripper_clearance_m=0.005))
    retargeter.collision.set_gripper_may_touch("cube", True)  # type: ignore[union-attr]
    q_grasp = _grasp_pose(profile, scene, model, retargeter)
    device = SimDevice(profile, scene=scene) if sensed else None
    if device is not None:
        device.connect()
    try:
        machine = ModeMachine(model, scene, retargeter, device)
        approach = _time_updates(machine, np.asarray(profile.home_rad, dtype=float), False, n, 0.0)
        # grasp the cube for real (the sim closes its fingers on it), then time the carry
        if device is not None:
            device.set_joint_positions_now(q_grasp)
            device.advance(0.2)
        machine.update(q_grasp, False, 100.0)
        machine.update(q_grasp, True, 100.1)
        if device is not None:
            device.close_gripper(blocking=True)
        if machine.update(q_grasp, True, 101.0).mode is not Mode.TRANSPORT:
            raise RuntimeError(f"{robot}: the benchmark's grasp failed: {machine.snapshot().reason}")
        transport = _time_updates(machine, q_grasp, True, n, 102.0)
    finally:
        if device is not None:
            device.disconnect()
    return {"robot": robot, "scene": scene_name, "sensor": "sim" if sensed else "none", "updates": n,
            "approach_median_us": float(np.median(approach) * 1e6),
            "approach_p99_us": float(np.percentile(approach, 99) * 1e6),
            "transport_median_us": float(np.median(transport) * 1e6),
            "transport_p99_us": float(np.percentile(transport, 99) * 1e6)}


def run(options: argparse.Namespace) -> dict[str, Any]:
    n = 200 if getattr(options, "quick", False) else 2000
    return {"cases": [_case(robot, scene, sensed, n) for robot, scene in CASES for sensed in (False, True)]}


def table(result: dict[str, Any]) -> str:
    lines = ["grasp mode machine: one update per control step [µs]",
             f"  {'arm':7s} {'scene':13s} {'sensor':6s} {'approach p50':>13s} {'p99':>8s} "
             f"{'transport p50':>14s} {'p99':>8s}"]
    for c in result["cases"]:
        lines.append(f"  {c['robot']:7s} {c['scene']:13s} {c['sensor']:6s} {c['approach_median_us']:13.0f} "
                     f"{c['approach_p99_us']:8.0f} {c['transport_median_us']:14.0f} {c['transport_p99_us']:8.0f}")
    return "\n".join(lines)
