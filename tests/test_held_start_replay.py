"""A recording started while the hand held the cube, just before setting it down (R pressed late
in the demo hand's act): the gripper is closed from its first step. It has no grasp to adapt, and
says so; replayed, the fingers come open to the first pose, close on the cube put back between
them, and set it down on the destination."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.runs.validation import record_demonstration
from handteach.teach.adapt import NoGraspError, find_segments
from handteach.teach.demonstration import Demonstration
from handteach.teach.playback import Player
from handteach.teach.store import read_demonstration


def test_a_recording_that_starts_holding_the_cube_replays_and_is_not_adapted(tmp_path: Path) -> None:
    profile, scene = load_profile("px100"), load_scene("seed_b")
    whole = read_demonstration(Path(record_demonstration(profile, scene, tmp_path)[0]))
    segments = find_segments(whole, RobotModel(profile), scene)
    assert segments.release_index is not None
    # from the last of the carry on, the cube lowered over the destination: closed from the first step
    start = segments.release_index - 3
    t0 = whole.steps[start].t_s
    carried = Demonstration(whole.info, [replace(s, t_s=s.t_s - t0) for s in whole.steps[start:]])
    assert carried.steps[0].gripper_closed
    with pytest.raises(NoGraspError, match="starts with the part already held") as refused:
        find_segments(carried, RobotModel(profile), scene)
    assert "holding the part" in refused.value.short
    with SimDevice(profile, scene=scene) as arm:
        result = Player(arm).play(carried)
        arm.advance(0.5)
        cube_m = arm.object_pose("cube")[0]
    assert result.ok, result.failed
    target = np.asarray(scene.target.position_m)
    assert np.linalg.norm(cube_m[:2] - target[:2]) <= scene.target_tolerance_m
