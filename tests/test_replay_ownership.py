"""A replay owns the arm, and its drift watchdog says what moved the arm off the plan: an object it
names, another command, or a controller that does not follow."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.mapping.seed_b import SeedBMapping
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.live import LiveController
from handteach.teach.playback import FastSimClock, PlaybackEvent, PlaybackOptions, Player
from test_live_control import script_hand


@pytest.fixture(scope="module")
def px100():
    return load_profile("px100")


def _sweep(profile, waist_from: float, waist_to: float, arm, n: int = 9, dt_s: float = 0.5) -> Demonstration:
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now"))
    for k in range(n):
        demo.append(DemoStep(k * dt_s, np.array([waist_from + (waist_to - waist_from) * k / (n - 1), *arm]), False))
    return demo


@pytest.mark.parametrize("seed", range(3))
def test_live_control_cannot_command_the_arm_during_a_replay(seed: int, px100) -> None:
    rng = np.random.default_rng(seed)
    arm = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 0.0]
    demo = _sweep(px100, rng.uniform(-1.0, -0.5), rng.uniform(0.5, 1.0), arm)
    with SimDevice(px100, scene="table") as sim:
        live = LiveController(sim, SeedBMapping(profile=px100), clock=lambda: sim.sim_time_s)
        # a hand far to one side, in the activation pose: live control would swing the waist there
        hand = script_hand(center=(rng.uniform(20.0, 80.0), 200.0), prof=110.0)
        frames = [0]

        def hand_in_view(event: PlaybackEvent) -> None:
            if event.kind in ("step", "approach_done"):
                frames[0] += 1
                live.step(hand)

        result = Player(sim).play(demo, on_event=hand_in_view)
        assert result.ok, result.failed
        assert frames[0] >= len(demo.steps) - 1
        assert live.stats.not_owner == frames[0] and live.stats.commands == 0, "no live frame reached the arm"
        np.testing.assert_allclose(sim.state().q_rad, demo.steps[-1].q_rad, atol=2e-2)
        assert sim.arm_control.owner is None, "the arm is given back at the end"
        # afterwards live control commands again
        assert live.step(hand).status == "sent"


def test_a_command_from_elsewhere_is_named_as_such(px100) -> None:
    demo = _sweep(px100, -0.8, 0.8, [0.0, 0.0, 0.0])
    with SimDevice(px100, scene="table") as sim:
        started: list[float] = []

        def another_program() -> None:
            # a second commander that does not ask the arm's control (another process, a bypass),
            # once, between two of the replay's steps
            if started and len(started) == 1 and sim.sim_time_s > started[0] + 1.2:
                started.append(sim.sim_time_s)
                sim.move_to(np.array([-0.9, 0.3, 0.3, 0.0]), 0.4, blocking=False)

        def on_event(event: PlaybackEvent) -> None:
            if event.kind == "cycle_start":
                started.append(event.time_s)

        player = Player(sim, clock=FastSimClock(sim, on_slice=another_program))
        result = player.play(demo, on_event=on_event)
        assert len(started) == 2
        assert result.drift is not None, "the arm was taken off the plan"
        assert result.drift.cause == "commanded" and "another command reached the arm" in result.drift.reason


def _scene_with_a_heavy_box(tmp_path: Path, position_m: np.ndarray) -> Path:
    path = tmp_path / "heavy_box.toml"
    path.write_text(f"""name = "heavy_box"
description = "A table with a heavy box the recording never saw."

[[objects]]
name = "box"
role = "graspable"
size_m = [0.04, 0.04, 0.24]
position_m = [{position_m[0]:.4f}, {position_m[1]:.4f}, 0.12]
mass_kg = 30.0
friction = 1.0
color_rgba = [0.3, 0.3, 0.8, 1.0]
""")
    return path


@pytest.mark.parametrize("seed", range(2))
def test_an_object_that_blocks_the_arm_is_named(seed: int, tmp_path: Path, px100) -> None:
    rng = np.random.default_rng(seed)
    arm = [rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), 0.0]
    demo = _sweep(px100, -0.9, 0.9, arm)
    reach = float(np.hypot(*RobotModel(px100).frame_position(np.array([0.0, *arm]))[:2]))
    waist = rng.uniform(-0.2, 0.4)
    box_m = 0.7 * reach * np.array([np.cos(waist), np.sin(waist)])
    scene = load_scene(_scene_with_a_heavy_box(tmp_path, box_m))
    with SimDevice(px100, scene=scene) as sim:
        result = Player(sim, PlaybackOptions(preflight=False), scene=scene).play(demo)
        assert result.drift is not None and not result.ok
        assert result.drift.cause == "blocked"
        assert result.drift.obstacles == ("box",) and "pushed or blocked by 'box'" in result.drift.reason
        assert sim.state().q_rad[0] < waist, "it did not pass the box"
