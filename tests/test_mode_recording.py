"""Grasp modes in recordings: stored per step, old files still open, the replay goes through them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.robot.kinematics import RobotModel
from handteach.robot.pick_place import pick_and_place_targets
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.teach.demonstration import STEP_MODES, DemoInfo, Demonstration, DemonstrationError, DemoStep
from handteach.teach.modes import Mode, ModeMachine
from handteach.teach.playback import PlaybackEvent, PlaybackOptions, Player
from handteach.teach.store import read_demonstration, write_demonstration

JOINTS = ("waist", "shoulder", "elbow", "wrist_angle")


def _info() -> DemoInfo:
    return DemoInfo("px100", JOINTS, "test", "2026-12-16T00:00:00Z")


@pytest.mark.parametrize("seed", range(3))
def test_fuzzed_modes_and_margins_survive_the_file(tmp_path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    demo = Demonstration(_info())
    for i in range(200):
        mode = None if rng.uniform() < 0.2 else str(rng.choice(STEP_MODES))
        margin = float(rng.normal()) if mode == "transport" and rng.uniform() < 0.8 else None
        demo.append(DemoStep(i / 30.0, rng.uniform(-1, 1, 4), bool(rng.uniform() < 0.5),
                             mode=mode, grasp_margin=margin))
    back = read_demonstration(write_demonstration(tmp_path / "d.mcap", demo))
    assert [s.mode for s in back.steps] == [s.mode for s in demo.steps]
    assert [s.grasp_margin for s in back.steps] == [s.grasp_margin for s in demo.steps]
    assert back.mode_sequence() == demo.mode_sequence()


def test_a_step_without_mode_is_the_old_format(tmp_path) -> None:
    step = DemoStep(0.5, np.zeros(4), False)
    assert set(step.to_json()) == {"t_s", "q_rad", "gripper_closed"}     # what older versions wrote
    assert DemoStep.from_json({"t_s": 0.5, "q_rad": [0, 0, 0, 0], "gripper_closed": True}).mode is None
    with pytest.raises(DemonstrationError, match="unknown grasp mode 'flying'"):
        DemoStep.from_json({"t_s": 0.5, "q_rad": [0, 0, 0, 0], "gripper_closed": True, "mode": "flying"})
    with pytest.raises(DemonstrationError, match="grasp_margin must be a number"):
        DemoStep.from_json({"t_s": 0, "q_rad": [0, 0, 0, 0], "gripper_closed": True, "grasp_margin": "big"})
    # a file of old steps opens with no modes, and plays without mode events
    demo = Demonstration(_info(), [DemoStep(i * 0.1, np.full(4, 0.01 * i), i > 5) for i in range(10)])
    back = read_demonstration(write_demonstration(tmp_path / "old.mcap", demo))
    assert back.mode_sequence() == [] and all(s.mode is None for s in back.steps)
    assert json.loads(json.dumps(back.steps[0].to_json())) == demo.steps[0].to_json()


def test_a_recording_made_through_the_modes_replays_with_the_same_mode_sequence(tmp_path) -> None:
    """Teach on the sim PX100 with the mode machine, save, replay on a fresh sim: the player
    goes through the same modes, and the cube really is carried while it says transport."""
    profile, scene = load_profile("px100"), load_scene("seed_b")
    model = RobotModel(profile)
    targets = pick_and_place_targets(profile, scene)
    arm = SimDevice(profile, scene=scene)
    arm.connect()
    demo = Demonstration(DemoInfo("px100", profile.arm_joints, "test", "2026-12-16T00:00:00Z"))
    try:
        machine = ModeMachine(model, scene, None, arm)
        q = np.asarray(arm.state().q_rad, dtype=float)
        for target in targets[:8]:
            q = np.asarray(target.q_rad, dtype=float)
            arm.move_to(q, target.move_s, blocking=False)
            (arm.close_gripper if target.gripper_closed else arm.open_gripper)(blocking=False)
            for _ in range(int((target.move_s + target.hold_s) * 30)):
                arm.advance(1.0 / 30.0)
                snap = machine.update(q, target.gripper_closed, arm.sim_time_s)
                demo.append(DemoStep(arm.sim_time_s, q.copy(), target.gripper_closed, mode=snap.mode.value))
    finally:
        arm.disconnect()
    taught = [t.after.value for t in machine.transitions]
    assert demo.mode_sequence() == ["approach", *taught] == ["approach", "grasp", "transport", "release", "approach"]
    back = read_demonstration(write_demonstration(tmp_path / "modes.mcap", demo))

    replay = SimDevice(profile, scene=scene)
    replay.connect()
    events: list[PlaybackEvent] = []
    lifted_in_transport: list[float] = []
    try:
        start = replay.object_pose("cube")[0]

        def on_event(event: PlaybackEvent) -> None:
            events.append(event)
            if event.kind == "step" and events and [e.mode for e in events if e.kind == "mode"][-1:] == ["transport"]:
                lifted_in_transport.append(float(replay.object_pose("cube")[0][2] - start[2]))

        result = Player(replay, PlaybackOptions(step_time_s=0.6, waypoint_spacing_rad=0.1)).play(
            back, cycles=1, on_event=on_event)
    finally:
        replay.disconnect()
    assert result.ok, result.failed
    assert [e.mode for e in events if e.kind == "mode"] == back.mode_sequence() == result.mode_sequences[0]
    assert max(lifted_in_transport) > 0.04, "the replayed transport carries the cube"
    assert Mode.TRANSPORT.value in result.mode_sequences[0]


def test_play_command_reports_the_mode_sequence(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    from handteach.cli import main

    profile = load_profile("px100")
    q = [np.asarray(t.q_rad, dtype=float) for t in pick_and_place_targets(profile, load_scene("seed_b"))]
    modes = ["approach", "approach", "grasp", "transport", "transport", "release", "approach"]
    closed = [False, False, True, True, True, False, False]
    poses = [q[0], q[1], q[1], q[3], q[4], q[4], q[7]]
    demo = Demonstration(DemoInfo("px100", profile.arm_joints, "test", "2026-12-16T00:00:00Z"),
                         [DemoStep(0.5 * i, p, c, mode=m) for i, (p, c, m) in enumerate(zip(poses, closed, modes,
                                                                                        strict=True))])
    path = write_demonstration(tmp_path / "m.mcap", demo)
    assert main(["play", str(path), "--device", "sim", "--loop", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    expected = ["approach", "grasp", "transport", "release", "approach"]
    assert out["mode_sequence"] == expected
    assert out["mode_sequences_played"] == [expected, expected]


def test_the_teach_machine_shows_the_replayed_mode(tmp_path) -> None:
    """What the GUI's GRASP tile shows while a recording plays: the recorded mode, in order."""
    from handteach.teach.machine import TeachMachine, TeachState

    profile = load_profile("px100")
    q = [np.asarray(t.q_rad, dtype=float) for t in pick_and_place_targets(profile, load_scene("seed_b"))]
    modes = ["approach", "grasp", "transport", "release", "approach"]
    poses = [q[1], q[1], q[3], q[4], q[7]]
    closed = [False, True, True, False, False]
    demo = Demonstration(DemoInfo("px100", profile.arm_joints, "test", "2026-12-16T00:00:00Z"),
                         [DemoStep(0.5 * i, p, c, mode=m) for i, (p, c, m) in enumerate(zip(poses, closed, modes,
                                                                                        strict=True))])
    arm = SimDevice(profile, scene=load_scene("seed_b"))
    arm.connect()
    try:
        machine = TeachMachine(lambda: _info(), None, Player(arm, PlaybackOptions(step_time_s=0.3)),
                               spawn=lambda fn: fn())    # play inline, on the sim's fast clock
        seen: list[str] = []

        def listener(snap) -> None:  # type: ignore[no-untyped-def]
            if snap.grasp_mode is not None and (not seen or seen[-1] != snap.grasp_mode):
                seen.append(snap.grasp_mode)

        machine.add_listener(listener)
        machine.select(demo, "modes")
        machine.press("P")
        assert machine.state is TeachState.IDLE and machine.snapshot().grasp_mode is None
    finally:
        arm.disconnect()
    assert seen == modes
