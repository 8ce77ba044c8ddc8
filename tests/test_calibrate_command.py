"""``handteach calibrate`` and the capture sequence it shares with the wizard: the demo hand
acts the prompts out to a saved profile on either arm; a jittery hand still calibrates, a
restless one is never captured, a real video that never visits the prompts saves nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from handteach.hand.landmarks import HandObservation
from handteach.mapping.calibration import calibrations_dir, fit_calibration, load_profile_named
from handteach.mapping.calibration_capture import CaptureSequence, fit_report
from handteach.robot.profile import load_profile
from handteach.tracking.demo_hand import calibration_place, demo_hand_space, demo_place
from handteach.tracking.sources import DemoSource


def _cli(*argv: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "handteach.cli", *argv], capture_output=True, text=True,
                          env=dict(os.environ), timeout=timeout_s)


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_calibrate_with_the_demo_hand_saves_a_profile_that_reopens(robot: str) -> None:
    run = _cli("calibrate", "--source", "demo", "--robot", robot, "--save", f"bench {robot}", "--json")
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    profile = load_profile(robot)
    assert len(report["points"]) == 7
    assert {"points", "residual_px_max", "residual_mm_max", "profile"} <= set(report)
    # the demo hand held still where each prompt asked: the fit is close in px and in mm
    assert 0 <= report["residual_px_max"] < 3.0
    assert 0 <= report["residual_mm_max"] < 15.0
    assert report["residual_px_max"] == max(p["residual_px"] for p in report["points"])
    assert set(report["joint_ranges"]) == set(profile.arm_joints[:3])
    for joint, r in report["joint_ranges"].items():   # each line ends at the joint limits
        j = profile.arm_joints.index(joint)
        assert sorted(r["joint_rad"]) == pytest.approx(sorted([profile.lower_rad[j], profile.upper_rad[j]]))
    path = Path(report["profile"]["path"])
    assert path == calibrations_dir() / f"bench {robot}.json" and path.is_file()
    saved = load_profile_named(f"bench {robot}")
    assert saved.robot == robot and len(saved.points) == 14     # 7 joint prompts, 7 hand-space prompts
    # the demo hand's wrist followed the gripper through a known similarity: the fit finds it
    cart = report["camera_to_workspace"]
    assert cart is not None, report["camera_to_workspace_note"]
    truth = demo_hand_space(profile)
    R = np.array(cart["R_cam_to_base"])
    angle_deg = np.degrees(np.arccos(np.clip((np.trace(R.T @ truth.R_cam_to_base) - 1.0) / 2.0, -1.0, 1.0)))
    assert angle_deg < 2.0 and abs(cart["scale"] / truth.scale - 1.0) < 0.02
    wrists = np.array([p["wrist_cam_m"] for p in report["hand_space_points"]])
    mapped = cart["scale"] * wrists @ R.T + np.array(cart["t_base_m"])
    assert np.max(np.linalg.norm(mapped - truth.apply(wrists), axis=1)) < 0.005
    assert len(report["hand_space_points"]) == 7 and max(p["residual_mm"] for p in report["hand_space_points"]) < 5
    assert saved.workspace is not None
    assert saved.seed_b.image_size == (640, 480)
    # the table a person reads says the same
    text = _cli("calibrate", "--robot", robot, "--save", f"again {robot}")
    assert text.returncode == 0 and "residual px" in text.stdout and f"again {robot}" in text.stdout


def _run_sequence(sequence: CaptureSequence, frames: int, jitter_px: float, rng: np.random.Generator,
                  restless_px: float = 0.0, place: Any = demo_place) -> int:
    source = DemoSource(paced=False, render=False)
    source.open()
    last = -1
    for _ in range(frames):
        if sequence.complete:
            break
        if sequence.index != last:
            last = sequence.index
            center, prof, flat = place(sequence.current_prompt, sequence.profile, source.image_size)
            source.direct(center, prof, move_s=float(rng.uniform(0.3, 1.5)), flat=flat)
        frame = source.read()
        obs = frame.observation
        assert obs is not None
        shift = rng.normal(0.0, jitter_px, 2) + (rng.uniform(-restless_px, restless_px, 2) if restless_px else 0.0)
        image_px = obs.image_px.copy()
        image_px[:, :2] += shift
        noisy = HandObservation(image_px, obs.world_m, obs.handedness, obs.score, obs.capture_time_s,
                                obs.image_size, obs.frame_index)
        sequence.feed(noisy, frame.index / source.fps)
    return sequence.index


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_jittery_hand_still_calibrates_to_the_prompts(seed: int) -> None:
    rng = np.random.default_rng(seed)
    robot = ["px100", "panda"][seed % 2]
    profile = load_profile(robot)
    sequence = CaptureSequence(profile, hold_s=float(rng.uniform(0.5, 1.5)))
    assert _run_sequence(sequence, 6000, jitter_px=float(rng.uniform(0.5, 2.5)), rng=rng) == 14
    result = fit_calibration(sequence.points, profile)
    report = fit_report(sequence.points, result, profile)
    assert report["residual_px_max"] < 6.0 and report["residual_mm_max"] < 30.0
    # the fitted mapping takes each prompt's place back to that prompt's joints
    from handteach.hand.features import compute_features
    from handteach.mapping.calibration_capture import seed_b_arm_pose
    from handteach.mapping.seed_b import SeedBMapping
    mapping = SeedBMapping(result.joint.config)
    assert result.cartesian is not None and result.cartesian.rms_m < 0.01   # a few px of jitter: mm
    for prompt in sequence.prompts[:7]:
        assert not prompt.hand_space
        center, prof = calibration_place(prompt.q_rad, profile)
        source = DemoSource(paced=False, render=False)
        source.open()
        source.direct(center, prof, move_s=0.0)
        obs = source.read().observation
        q = seed_b_arm_pose(mapping, compute_features(obs), profile)
        assert np.all(q >= profile.lower_rad) and np.all(q <= profile.upper_rad)
        assert np.max(np.abs(q[:3] - prompt.q_rad[:3])) < 0.08


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_a_hand_that_does_not_follow_the_gripper_in_3d_gets_no_cartesian_fit(robot: str) -> None:
    """At the hand-space prompts the hand stays where the joint prompts put it (a picture
    place, not the gripper's 3D place): the joint fit stands, the Cartesian one is refused
    with its reason and the mapping keeps its present transform."""
    profile = load_profile(robot)
    sequence = CaptureSequence(profile, hold_s=0.5)

    def picture_place(prompt: Any, profile: Any, size: tuple[int, int]) -> tuple[tuple[float, float], float, bool]:
        center, prof = calibration_place(prompt.q_rad, profile, size)
        return center, prof, False

    assert _run_sequence(sequence, 6000, jitter_px=0.0, rng=np.random.default_rng(3), place=picture_place) == 14
    result = fit_calibration(sequence.points, profile)
    assert result.cartesian is None
    assert "Cartesian fit refused" in result.cartesian_note and "cm RMS" in result.cartesian_note
    report = fit_report(sequence.points, result, profile)
    assert report["camera_to_workspace"] is None and report["residual_px_max"] < 3.0
    assert all(p["residual_mm"] is None for p in report["hand_space_points"])


def test_a_hand_that_never_holds_still_is_never_captured() -> None:
    rng = np.random.default_rng(5)
    sequence = CaptureSequence(load_profile("px100"))
    assert _run_sequence(sequence, 600, jitter_px=0.0, rng=rng, restless_px=40.0) == 0


def test_a_hand_left_where_point_1_was_is_refused() -> None:
    profile = load_profile("px100")
    sequence = CaptureSequence(profile)
    source = DemoSource(paced=False, render=False)
    source.open()
    center, prof = calibration_place(sequence.prompts[0].q_rad, profile)
    source.direct(center, prof, move_s=0.2)
    refusals = []
    for _ in range(200):
        frame = source.read()
        event = sequence.feed(frame.observation, frame.index / source.fps)
        if event.refused:
            refusals.append(event.refused)
    assert sequence.index == 1
    assert refusals and "where point 1 was captured" in refusals[0]


def test_a_video_that_never_visits_the_prompts_saves_nothing(shared_data: Path) -> None:
    run = _cli("calibrate", "--source", str(shared_data / "mediapipe_samples_hand.mp4"), "--save", "video")
    assert run.returncode == 1
    assert "the source ended with" in run.stderr and "nothing saved" in run.stderr
    assert "Traceback" not in run.stderr
    assert not (calibrations_dir() / "video.json").exists()
