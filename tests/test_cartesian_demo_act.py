"""The Cartesian demo act as the window plays it: in view at any motion scale, looped from where it
began, watching the arm so that a clutch re-anchored after a hold does not leave it off its path."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.mapping.cartesian import CartesianMapping
from handteach.mapping.workspace import WorkspaceTransform
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.teach.live import LiveController
from handteach.teach.modes import Mode, ModeMachine
from handteach.tracking.cartesian_demo_hand import (
    MAX_CORRECTION_M,
    PickAndPlaceActPlan,
    has_pick_and_place,
    pick_and_place_act,
)

FPS = 30.0


def _frames(act, fps: float = FPS):  # type: ignore[no-untyped-def]
    return [act.observation_at(i / fps, i / fps, i) for i in range(int(act.duration_s * fps) + 1)]


@pytest.mark.parametrize("robot", ["panda", "px100"])
def test_the_act_stays_in_view_at_the_uncalibrated_scale_and_ends_where_it_began(robot: str) -> None:
    profile = load_profile(robot)
    scene = load_scene(profile.default_scene)
    assert has_pick_and_place(scene) and not has_pick_and_place(load_scene("table"))
    model = RobotModel(profile)
    # at a scale of 1 the hand travels the arm's own path: the whole act is fitted into the picture
    act = pick_and_place_act(model, scene, profile.home_rad, WorkspaceTransform(), fit_in_view=True,
                             return_to_start=True)
    observations = _frames(act)
    assert all(o.is_valid() for o in observations)
    xy = np.concatenate([o.image_px[:, :2] for o in observations])
    assert xy.min() >= 0.0 and np.all(xy.max(axis=0) <= (640.0, 480.0))
    # looped, the act starts each time from where the tool is: it brings it back before the fist
    start_m = model.frame_pose(profile.home_rad)[:3, 3]
    end_m, pinch, activation = act.state_at(act.duration_s)
    np.testing.assert_allclose(end_m, start_m, atol=1e-9)
    assert pinch == 0.0 and activation == 0.0
    before_fist_m, _, active = act.state_at(act.duration_s - 1.3)   # the hold before the closing fist
    np.testing.assert_allclose(before_fist_m, start_m, atol=1e-9)
    assert active == 1.0


def test_watching_the_arm_makes_up_for_where_it_stands_off_the_act_and_no_more_than_its_bound() -> None:
    profile = load_profile("panda")
    scene = load_scene(profile.default_scene)
    model = RobotModel(profile)
    q_home = np.asarray(profile.home_rad, dtype=float)
    tool_start_m = model.frame_pose(q_home)[:3, 3]
    offset_m = np.array([0.0, 0.03, -0.02])   # a re-anchored clutch: the arm stands this far off the act
    act = pick_and_place_act(model, scene, q_home, WorkspaceTransform(), fit_in_view=True)
    plain = pick_and_place_act(model, scene, q_home, WorkspaceTransform(), fit_in_view=True)
    target_m = np.asarray(act._keys[2].tool_m)   # the first pose of the act: over the cube
    arm = {"tool_m": tool_start_m}
    act._arm_tool_m = lambda: arm["tool_m"]
    t_reached = act._starts[2]
    # during the lead-in (a fist, then the fingers come up) the clutch engages wherever the arm
    # is: nothing to make up for
    for i in range(int((act._starts[1] + act._keys[1].hold_s) * FPS)):
        act.watch_arm(i / FPS)
    np.testing.assert_array_equal(act.correction_m, 0.0)
    # the arm, held still off the first pose: the hand moves to bring it there
    arm["tool_m"] = target_m + offset_m
    t = t_reached
    for _ in range(int(1.5 * FPS)):
        t += 1.0 / FPS
        act.watch_arm(t)
    assert np.dot(act.correction_m, -offset_m) > 0.5 * np.dot(offset_m, offset_m)
    assert not np.allclose(act.landmarks_at(t)[0], plain.landmarks_at(t)[0])
    # an arm that does not follow at all: the hand's correction stays bounded (in the picture)
    arm["tool_m"] = target_m + np.array([0.0, 0.5, 0.5])
    for _ in range(int(3.0 * FPS)):
        t += 1.0 / FPS
        act.watch_arm(t)
    assert np.linalg.norm(act.correction_m) <= MAX_CORRECTION_M + 1e-9
    assert act.observation_at(t, t).is_valid()
    # the act begins again (a restart or a loop): from the plan again
    act.watch_arm(0.0)
    np.testing.assert_array_equal(act.correction_m, 0.0)


def test_the_window_act_picks_the_cube_though_the_live_loop_holds_now_and_then() -> None:
    """The window's Cartesian mapping (uncalibrated: scale 1) and live loop; the loop holds the arm
    every ~2 s as a late control step on a busy machine makes its watchdog do, which re-anchors
    the clutch wherever the arm then is. The hand watching the arm still picks and places."""
    profile = load_profile("panda")
    scene = load_scene(profile.default_scene)
    device = SimDevice(profile, scene=scene)
    device.connect()
    try:
        mapping = CartesianMapping(profile, scene=scene)
        live = LiveController(device, mapping, clock=lambda: device.sim_time_s)
        modes = ModeMachine(mapping.robot, scene, mapping.retargeter, device)
        live.add_observer(lambda e: modes.update(e.q_rad, e.gripper_closed, device.sim_time_s,
                                                 mapping.last_recommendation))
        plan = PickAndPlaceActPlan(profile, scene, np.asarray(profile.home_rad, dtype=float), mapping.transform,
                                   lead_in_s=1.0, arm_q_rad=lambda: device.state().q_rad)
        act = plan.build((640, 480))
        start_m, _ = device.object_pose("cube")
        seen: list[Mode] = []
        highest_m = start_m[2]
        for i in range(int(act.duration_s * FPS) + 1):
            live.step(act.observation_at(i / FPS, device.sim_time_s, i))
            if i % 60 == 59:
                live.hold()
            device.advance(1.0 / FPS)
            mode = modes.snapshot().mode
            if not seen or seen[-1] is not mode:
                seen.append(mode)
            highest_m = max(highest_m, float(device.object_pose("cube")[0][2]))
        assert seen[:4] == [Mode.APPROACH, Mode.GRASP, Mode.TRANSPORT, Mode.RELEASE]
        assert highest_m > start_m[2] + 0.05
        target = scene.target
        assert target is not None
        end_m, _ = device.object_pose("cube")
        assert np.linalg.norm(end_m[:2] - np.asarray(target.position_m[:2])) < 0.05
    finally:
        device.disconnect()
