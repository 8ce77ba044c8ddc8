"""A replay looped on the simulator: before each cycle the parts go back where the demonstration
found them, and the arm's return from the destination to the first pose must not sweep through
them (put back first, the cube stood in the way of a recording begun above it: 'pushed or blocked
by cube' in the second cycle). Recordings begun at random moments before the grasp, each looped
three times: every cycle places the cube on the destination."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.runs.validation import record_demonstration
from handteach.teach.demonstration import Demonstration
from handteach.teach.playback import FastSimClock, PlaybackEvent, PlaybackOptions, Player
from handteach.teach.store import read_demonstration

LEADS_S = [3.0, *np.round(np.random.default_rng(2612).uniform(0.5, 4.0, 2), 2)]


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> Demonstration:
    path, _ = record_demonstration(load_profile("px100"), load_scene("seed_b"), tmp_path_factory.mktemp("loop"),
                                   stem="taught")
    return read_demonstration(Path(path))


def _begun_before_the_grasp(demo: Demonstration, lead_s: float) -> Demonstration:
    """The recording as if R had been pressed lead_s before the grasp (its steps from there, from 0 s)."""
    grasp = next(i for i, step in enumerate(demo.steps) if step.gripper_closed)
    k = min(range(grasp), key=lambda i: abs(demo.steps[i].t_s - (demo.steps[grasp].t_s - lead_s)))
    t0 = demo.steps[k].t_s
    return Demonstration(demo.info, [replace(step, t_s=step.t_s - t0) for step in demo.steps[k:]])


@pytest.mark.parametrize("lead_s", LEADS_S)
def test_every_cycle_of_a_looped_replay_places_the_cube(taught: Demonstration, lead_s: float) -> None:
    demo = _begun_before_the_grasp(taught, float(lead_s))
    scene = load_scene("seed_b")
    assert scene.target is not None
    with SimDevice(load_profile("px100"), scene=scene) as sim:
        target_xy = sim.object_pose(scene.target.name)[0][:2]
        placed_mm: list[float] = []

        def on_event(event: PlaybackEvent) -> None:
            if event.kind == "cycle_done":
                sim.advance(0.5)
                cube = sim.object_pose("cube")[0]
                placed_mm.append(float(np.linalg.norm(cube[:2] - target_xy)) * 1000.0)

        result = Player(sim, PlaybackOptions(timing="recorded"), clock=FastSimClock(sim)).play(
            demo, cycles=3, on_event=on_event)
    assert result.ok, result.failed
    assert result.cycles_done == 3 and len(placed_mm) == 3
    assert max(placed_mm) < scene.target_tolerance_m * 1000.0, placed_mm
