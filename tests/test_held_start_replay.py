"""A recording started while the hand held the cube (R pressed in the middle of the demo hand's
act): the gripper is closed from its first step. It has no grasp to adapt, and says so; replayed,
the fingers come open to the first pose, close on the cube put back between them (held there, in
the air, until both fingers touch it), and set it down on the destination."""

from __future__ import annotations

from collections.abc import Callable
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
from handteach.teach.playback import PlaybackEvent, PlaybackResult, Player
from handteach.teach.store import read_demonstration


@pytest.fixture(scope="module")
def whole_px100(tmp_path_factory: pytest.TempPathFactory) -> Demonstration:
    """A whole pick-and-place on the PX100 (its scene: the cube on a platform, the destination on the table)."""
    folder = tmp_path_factory.mktemp("held-start")
    return read_demonstration(Path(record_demonstration(load_profile("px100"), load_scene("seed_b"), folder)[0]))


def _from_step(whole: Demonstration, start: int) -> Demonstration:
    t0 = whole.steps[start].t_s
    return Demonstration(whole.info, [replace(s, t_s=s.t_s - t0) for s in whole.steps[start:]])


def _replayed(demo: Demonstration, set_up: Callable[[SimDevice], None] | None = None
              ) -> tuple[PlaybackResult, list[PlaybackEvent], float]:
    """demo played on a fresh simulated PX100 in its scene (``set_up(arm)`` first): the result, its
    events, and how far from the destination the cube came to rest [m]."""
    scene = load_scene("seed_b")
    events: list[PlaybackEvent] = []
    with SimDevice(load_profile("px100"), scene=scene) as arm:
        if set_up is not None:
            set_up(arm)
        result = Player(arm).play(demo, on_event=events.append)
        arm.advance(0.5)
        cube_m = arm.object_pose("cube")[0]
    target = np.asarray(scene.target.position_m)
    return result, events, float(np.linalg.norm(cube_m[:2] - target[:2]))


def test_a_recording_that_starts_holding_the_cube_replays_and_is_not_adapted(whole_px100: Demonstration) -> None:
    profile, scene = load_profile("px100"), load_scene("seed_b")
    whole = whole_px100
    segments = find_segments(whole, RobotModel(profile), scene)
    assert segments.release_index is not None
    # from the last of the carry on, the cube lowered over the destination: closed from the first step
    carried = _from_step(whole, segments.release_index - 3)
    assert carried.steps[0].gripper_closed
    with pytest.raises(NoGraspError, match="starts with the part already held") as refused:
        find_segments(carried, RobotModel(profile), scene)
    assert "holding the part" in refused.value.short
    result, _, off_m = _replayed(carried)
    assert result.ok, result.failed
    assert off_m <= scene.target_tolerance_m


@pytest.mark.parametrize("share", [0.4, 0.8], ids=["mid-carry", "over-the-destination"])
def test_a_recording_begun_with_the_cube_in_the_air_carries_it_to_the_destination(
        whole_px100: Demonstration, share: float) -> None:
    """Put back at its first pose before the arm got there, the cube fell: the replay closed on
    nothing and set the empty fingers down on it (the drift watchdog stopped it, blocked by the cube)."""
    profile, scene = load_profile("px100"), load_scene("seed_b")
    segments = find_segments(whole_px100, RobotModel(profile), scene)
    assert segments.release_index is not None
    start = segments.grasp_index + int(share * (segments.release_index - segments.grasp_index))
    carried = _from_step(whole_px100, start)
    assert carried.steps[0].gripper_closed
    # the cube rests on the table at 0.02 m, on its platform at 0.15 m: it begins in the air
    assert carried.steps[0].objects["cube"].position_m[2] >= 0.06
    result, _, off_m = _replayed(carried)
    assert result.ok, result.failed
    assert off_m <= scene.target_tolerance_m


@pytest.mark.parametrize("offset", [-2, 2], ids=["fingers-open-round-the-cube", "cube-gripped"])
def test_p_pressed_while_the_arm_stands_at_the_cube_lifts_off_first(whole_px100: Demonstration,
                                                                  offset: int) -> None:
    """P right after R, the live hand still at work: the arm stands with its fingers round the cube on
    the platform, open or closed on it. The approach opens them, lifts them straight off, then goes to
    the first pose (before, it swept them sideways through the cube, which the grasp then missed)."""
    profile, scene = load_profile("px100"), load_scene("seed_b")
    segments = find_segments(whole_px100, RobotModel(profile), scene)
    at = whole_px100.steps[segments.grasp_index + offset]

    def arm_at_the_cube(arm: SimDevice) -> None:
        arm.set_joint_positions_now(at.measured_q_rad if at.measured_q_rad is not None else at.q_rad)
        arm.restore_objects({name: (p.position_m, p.quaternion_xyzw) for name, p in at.objects.items()},
                            clearance_m=None)
        if at.gripper_closed:
            arm.close_gripper(blocking=False)
        arm.advance(1.0)

    result, events, off_m = _replayed(whole_px100, arm_at_the_cube)
    assert result.ok, result.failed
    assert "lifted off the parts first" in next(e for e in events if e.kind == "approach").message
    assert off_m <= scene.target_tolerance_m


def test_commands_that_pressed_into_the_platform_replay_where_the_arm_was_stopped(whole_px100: Demonstration) -> None:
    """Live, on a busy machine, the hand's commands pressed the fingers a few millimetres into the
    platform while the arm stood on its surface: the preflight refused the whole recording. Those
    steps are replayed at the pose the arm measurably held; a command into the scene that no
    measured pose explains is still refused."""
    profile, scene = load_profile("px100"), load_scene("seed_b")
    segments = find_segments(whole_px100, RobotModel(profile), scene)
    shoulder = profile.arm_joints.index("shoulder")
    pressed = list(whole_px100.steps)
    at_grasp = range(segments.grasp_index - 3, segments.grasp_index + 3)
    for i in at_grasp:   # the commands lean further down than the arm went
        q = pressed[i].q_rad.copy()
        q[shoulder] += 0.25
        pressed[i] = replace(pressed[i], q_rad=q)
    result, _, off_m = _replayed(Demonstration(whole_px100.info, pressed))
    assert result.ok, result.failed
    assert result.steps_as_measured >= len(at_grasp)
    assert off_m <= scene.target_tolerance_m
    unexplained = [replace(s, measured_q_rad=None) if i in at_grasp else s for i, s in enumerate(pressed)]
    refused, _, _ = _replayed(Demonstration(whole_px100.info, unexplained))
    assert refused.failed is not None and "preflight refused" in refused.failed and "platform" in refused.failed
