"""The demo hand: its landmarks show the scripted features, and its default act is a real
pick-and-place in the Seed-B scene when it drives the arm through the live pipeline."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.hand.features import compute_features
from handteach.mapping.seed_b import SeedBMapping
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.teach.live import LiveController
from handteach.tracking.demo_hand import (
    DemoHand,
    DemoKeyframe,
    JointTarget,
    demo_script_from_joint_targets,
    seed_b_pick_and_place_targets,
)
from handteach.tracking.sources import DemoSource


def test_landmarks_show_the_scripted_features_at_every_hold():
    script = [DemoKeyframe((200.0, 260.0), 80.0, hold_s=0.5),
              DemoKeyframe((420.0, 200.0), 150.0, pinch_closed=True, move_s=1.0, hold_s=0.5),
              DemoKeyframe((300.0, 300.0), 100.0, active=False, move_s=0.5, hold_s=0.5),
              DemoKeyframe((300.0, 300.0), 100.0, visible=False, move_s=0.2, hold_s=0.5)]
    demo = DemoHand(script)
    mapping = SeedBMapping()
    holds = [0.25, 1.75, 2.75, 3.5]
    for key, t in zip(script, holds, strict=True):
        obs = demo.observation_at(t, capture_time_s=t)
        if not key.visible:
            assert obs is None
            continue
        assert obs.is_valid()
        f = compute_features(obs)
        assert f.center_px == pytest.approx(key.center_px)
        assert f.prof_px == pytest.approx(key.prof_px)
        assert f.active == key.active
        threshold = mapping.config.pinch_threshold_px
        assert (f.pinch_px < threshold) if key.pinch_closed else (f.pinch_px > 1.5 * threshold)


def test_image_and_world_landmarks_are_one_hand():
    demo = DemoHand([DemoKeyframe((300.0, 250.0), 120.0)])
    obs = demo.observation_at(0.0, 0.0)
    # image = centre + s * world (scaled orthographic camera), one s for all 21 points
    d_img = obs.image_px[:, :2] - obs.image_px[:, :2].mean(axis=0)
    d_world = obs.world_m[:, :2] - obs.world_m[:, :2].mean(axis=0)
    s = float(np.sum(d_img * d_world) / np.sum(d_world * d_world))
    assert np.allclose(d_img, s * d_world, atol=1e-9)
    hand_length_m = np.linalg.norm(obs.world_m[9] - obs.world_m[0])
    assert 0.07 < hand_length_m < 0.11          # an adult palm, in metres


def test_script_from_joint_targets_acts_out_those_joints():
    targets = [JointTarget((0.5, -0.3, 0.4, 0.0), False, 1.0, 0.5),
               JointTarget((-1.2, 0.9, -0.8, 0.0), True, 1.0, 0.5)]
    script = demo_script_from_joint_targets(targets, image_size=(640, 480))
    demo = DemoHand(script)
    mapping = SeedBMapping()
    # the lead-in is a fist (no command), then each target's hold
    assert mapping.map(demo.observation_at(0.5, 0.0), np.zeros(4)) is None
    t = 0.0
    ends = []
    for key in script:
        t += key.move_s + key.hold_s
        ends.append(t - 0.05)
    for target, t_hold in zip(targets, ends[1:], strict=True):
        cmd = mapping.map(demo.observation_at(t_hold, 0.0), np.zeros(4))
        assert cmd is not None
        assert cmd.q_rad == pytest.approx(np.asarray(target.q_rad), abs=1e-9)
        assert cmd.gripper_closed == target.gripper_closed


def test_default_targets_reach_the_seed_b_cube_and_destination():
    profile = load_profile("px100")
    model = RobotModel(profile)
    scene = load_scene("seed_b")
    targets = seed_b_pick_and_place_targets()
    assert all(profile.within_limits(np.asarray(t.q_rad)) and t.q_rad[3] == 0.0 for t in targets)
    grasps = [t for t in targets if t.gripper_closed]
    assert model.frame_position(np.asarray(grasps[0].q_rad)) == pytest.approx(scene.get("cube").position_m, abs=1e-3)
    place = np.asarray(grasps[-1].q_rad)
    # released just outward of the target, on the line from the base through it: the tilted cube
    # tips back towards the base as it lands (the validation shows where it comes to rest)
    target_xy = np.asarray(scene.target.position_m[:2])
    offset = model.frame_position(place)[:2] - target_xy
    radial = target_xy / np.linalg.norm(target_xy)
    assert 0.0 < offset @ radial < 0.5 * scene.get("cube").size_m[0]
    assert abs(offset @ np.array([-radial[1], radial[0]])) < 1e-3


def test_demo_hand_does_the_pick_and_place_through_the_live_pipeline():
    profile = load_profile("px100")
    sim = SimDevice(profile)
    sim.connect()
    try:
        controller = LiveController(sim, SeedBMapping(profile=profile), clock=lambda: sim.sim_time_s)
        source = DemoSource(paced=False, render=False)
        source.open()
        lifted = 0.0
        for frame in source:
            obs = frame.observation
            # the frame's capture time on the sim's clock, as a camera would stamp it
            controller.step(None if obs is None else dataclasses.replace(obs, capture_time_s=sim.sim_time_s))
            sim.advance(1.0 / source.fps)
            lifted = max(lifted, float(sim.object_pose("cube")[0][2]))
        sim.advance(1.0)
        cube = sim.object_pose("cube")[0]
        scene = sim.scene
        assert lifted > scene.get("cube").position_m[2] + 0.03          # carried, not pushed
        assert np.linalg.norm(cube[:2] - np.asarray(scene.target.position_m[:2])) < scene.target_tolerance_m
        assert cube[2] == pytest.approx(0.02, abs=0.005)                 # resting on the table
        assert controller.stats.commands > 300
    finally:
        sim.disconnect()


def test_the_source_counts_each_run_of_its_act_but_not_a_place_it_was_sent_to():
    """A window sets the simulated parts out afresh whenever the act begins a run: the count goes up
    at the start, at every loop and at a restart, and stays while the hand holds a directed place."""
    script = [DemoKeyframe((320.0, 240.0), 100.0, hold_s=0.5), DemoKeyframe((360.0, 240.0), 100.0, move_s=0.5)]
    source = DemoSource(script, fps=30.0, paced=False, loop=True, render=False)
    source.open()
    duration_frames = int(round(DemoHand(script).duration_s * source.fps))
    counts = []
    for _ in range(3 * duration_frames + 2):
        source.read()
        counts.append(source.acts_begun)
    assert counts[0] == 1
    assert counts[-1] == 4, "three loops after the first run"
    assert sorted(counts) == counts
    source.direct((100.0, 100.0), 90.0)
    for _ in range(3 * duration_frames):
        source.read()
    assert source.acts_begun == 4, "a directed place is no run of the act"
    source.direct(None)     # back to its act, from its start
    source.read()
    assert source.acts_begun == 5
