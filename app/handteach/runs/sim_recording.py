"""Recordings made the way the app makes them, on the sim's fast clock: the demo hand acts out
joint targets (given, or random ones), the live loop drives the simulated arm, the teach
machine records through the real writer, with measured state and object poses. For tests,
benchmarks and sample data sets; no camera or window needed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handteach.devices.sim import SimDevice
from handteach.mapping.seed_b import SeedBMapping
from handteach.robot.pick_place import JointTarget
from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo
from handteach.teach.live import LiveController
from handteach.teach.machine import TeachMachine
from handteach.teach.step_probe import device_probe
from handteach.teach.store import DemoWriter, now_utc_iso
from handteach.tracking.demo_hand import DemoHand, demo_script_from_joint_targets


def random_targets(rng: np.random.Generator, count: int) -> list[JointTarget]:
    profile = load_profile("px100")
    mid = 0.5 * (profile.lower_rad + profile.upper_rad)
    span = 0.25 * (profile.upper_rad - profile.lower_rad)
    return [JointTarget(tuple(mid + rng.uniform(-1, 1, profile.dof) * span), bool(rng.integers(2)),
                        float(rng.uniform(0.4, 0.9)), float(rng.uniform(0.1, 0.4))) for _ in range(count)]


def record_on_sim(path: Path, seed: int, targets: int | list[JointTarget] = 3, fps: float = 30.0,
                  source: str = "demo") -> Path:
    """Record one demonstration into ``path`` (random targets, or the given ones); returns the path."""
    rng = np.random.default_rng(seed)
    profile = load_profile("px100")
    device = SimDevice(profile, realtime=False)
    device.connect()
    mapping = SeedBMapping(profile=profile)
    acted = random_targets(rng, targets) if isinstance(targets, int) else targets
    hand = DemoHand(demo_script_from_joint_targets(acted, lead_in_s=0.3))
    now = [0.0]
    controller = LiveController(device, mapping, clock=lambda: now[0])
    info = DemoInfo(profile.name, profile.arm_joints, "test", now_utc_iso(), source=source,
                    mapping={"name": mapping.name}, scene=device.scene_name, nominal_rate_hz=fps)
    teach = TeachMachine(lambda: info, lambda i, on_error: DemoWriter(path, i, on_error=on_error),
                         probe=device_probe(device))
    controller.add_observer(teach.on_command)
    controller.add_state_observer(teach.on_state_seen)
    started = teach.press("R")
    if not started.accepted:
        device.disconnect()
        raise RuntimeError(f"cannot record: {started.reason}")
    for i in range(int(hand.duration_s * fps)):
        now[0] = i / fps
        observation = hand.observation_at(now[0], now[0], i)
        if observation is not None:
            teach.on_observation(observation)
        controller.step(observation)
        device.advance(1.0 / fps)
    teach.press("R")
    closed = teach.wait_recorder_closed(10.0)
    device.disconnect()
    if not closed:
        raise RuntimeError(f"{path.name}: the recording did not close within 10 s")
    return path
