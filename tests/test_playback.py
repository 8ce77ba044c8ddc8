"""A demonstration taught from a real video saves, reopens and replays on the sim arm."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.playback import PlaybackOptions, Player, waypoint_indices
from handteach.teach.store import DemoLibrary, read_demonstration


@pytest.fixture(scope="module")
def px100():
    return load_profile("px100")


def _record_from_video(video: Path, library: DemoLibrary, profile) -> Path:
    import cv2

    from handteach.devices.null import NullDevice
    from handteach.mapping.seed_b import SeedBMapping
    from handteach.teach.live import LiveController
    from handteach.teach.machine import TeachMachine
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker
    from handteach.tracking.sources import VideoSource

    source = VideoSource(video, paced=False)
    source.open()
    video_time = [0.0]
    device = NullDevice(profile)
    device.connect()
    mapping = SeedBMapping(profile=profile)
    teach = TeachMachine(lambda: DemoInfo(profile.name, profile.arm_joints, "test", "now", source=video.name,
                                          mapping={"name": mapping.name}),
                         lambda info, on_error: library.create_writer(info, "video", on_error=on_error))
    # the live loop runs on the video's own clock, as if a camera delivered it at its frame rate
    controller = LiveController(device, mapping, clock=lambda: video_time[0])
    controller.add_observer(teach.on_command)
    assert teach.press("R").accepted
    with MediaPipeTracker() as tracker:
        while (frame := source.read()) is not None:
            video_time[0] = frame.index / source.fps
            # The clip shows a hand hanging fingers down, which is Seed B's "control off" pose;
            # turned upside down (a rotation: still a right hand) it is a raised, teaching hand.
            frame = dataclasses.replace(frame, capture_time_s=video_time[0],
                                        image=cv2.rotate(frame.image, cv2.ROTATE_180))
            observation = tracker.track(frame)
            if observation is not None:
                teach.on_observation(observation)
            controller.step(observation)
    source.close()
    result = teach.press("R")
    assert result.accepted, result.reason
    assert teach.wait_recorder_closed(10.0)
    assert teach.last_path is not None
    return teach.last_path


def test_a_recording_from_video_replays_on_the_sim_arm(shared_data: Path, tmp_path: Path, px100) -> None:
    library = DemoLibrary(tmp_path / "demos")
    path = _record_from_video(shared_data / "mediapipe_samples_hand.mp4", library, px100)
    demo = read_demonstration(path)
    assert not demo.recovered
    assert len(demo.steps) >= 190, "the open hand is tracked and active in (nearly) all 202 frames"
    assert len(demo.observations) >= len(demo.steps)
    q = demo.q_array()
    assert np.ptp(q[:, 1]) > 0.3, "the hand comes towards the camera: the shoulder moves"
    assert library.names() == ["video"]

    with SimDevice(px100, scene="table") as arm:
        player = Player(arm, PlaybackOptions(timing="fixed"))   # Seed B: 3 s approach, 0.6 s a step
        reached = []
        result = player.play(demo, on_event=lambda e: reached.append(e.step) if e.kind == "step" else None)
        assert result.ok, result.failed
        assert reached == list(range(1, len(demo.steps))), "every step, in order"
        assert len(result.step_errors_rad) == len(demo.steps) - 1
        assert result.max_step_error_rad <= 1e-2
        np.testing.assert_allclose(arm.state().q_rad, demo.steps[-1].q_rad, atol=1e-2)


def _line_demo(profile, n: int = 40) -> Demonstration:
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now"))
    for i in range(n):
        demo.append(DemoStep(i * 0.1, np.array([0.02 * i, 0.2, -0.3, 0.1]), i >= n // 2))
    return demo


def test_a_far_arm_approaches_slowly_and_starts_within_tolerance(px100) -> None:
    demo = _line_demo(px100)
    options = PlaybackOptions(approach_time_s=2.0, approach_speed_rad_s=0.5, step_time_s=0.3)
    with SimDevice(px100, scene="table") as arm:
        start_q = arm.state().q_rad                        # the sleep pose, far from the first step
        distance = float(np.max(np.abs(start_q - demo.steps[0].q_rad)))
        assert distance > 1.5
        events = []
        result = Player(arm, options).play(demo, on_event=events.append)
        assert result.ok
        approach = next(e for e in events if e.kind == "approach")
        done = next(e for e in events if e.kind == "approach_done")
        timestep_s = arm.config.timestep_s
        assert done.time_s - approach.time_s >= distance / 0.5 - timestep_s, "velocity-scaled, not the 2 s default"
        first_step = next(e for e in events if e.kind == "step")
        assert first_step.time_s >= done.time_s
        gripper = [e for e in events if e.kind == "gripper"]
        assert [(e.step, e.gripper_closed) for e in gripper] == [(20, True)]


def test_the_approach_time_is_bounded() -> None:
    with pytest.raises(ValueError, match="2–10 s"):
        PlaybackOptions(approach_time_s=1.0)
    with pytest.raises(ValueError, match="2–10 s"):
        PlaybackOptions(approach_time_s=12.0)


def test_stop_from_another_thread_holds_the_arm(px100) -> None:
    demo = _line_demo(px100, 80)
    with SimDevice(px100, scene="table", realtime=True) as arm:
        player = Player(arm, PlaybackOptions(approach_time_s=2.0, step_time_s=0.3))
        results = []
        worker = threading.Thread(target=lambda: results.append(player.play(demo, cycles=None, loop=lambda: True)))
        worker.start()
        threading.Event().wait(2.5)                        # into the approach/steps
        player.stop()
        worker.join(2.0)
        assert not worker.is_alive(), "play() returns promptly after stop()"
        assert results and results[0].stopped
        stopped_at = arm.state().q_rad
        threading.Event().wait(0.1)                        # the servo brakes
        held = arm.state().q_rad
        assert np.max(np.abs(held - stopped_at)) < 0.05
        assert np.max(np.abs(held - demo.steps[0].q_rad)) > 0.1, "stopped on the way, not at the target"
        threading.Event().wait(0.5)
        assert np.max(np.abs(arm.state().q_rad - held)) < 2e-3, "the arm holds where it stopped"


def test_recorded_timing_and_waypoints(px100) -> None:
    demo = _line_demo(px100)
    assert waypoint_indices(demo, None) == list(range(40))
    kept = waypoint_indices(demo, 0.099)
    assert kept[0] == 0 and kept[-1] == 39 and 20 in kept, "first, last and the gripper change stay"
    assert all(b - a <= 5 for a, b in zip(kept, kept[1:], strict=False))
    with SimDevice(px100, scene="table") as arm:
        events = []
        result = Player(arm, PlaybackOptions(timing="recorded")).play(demo, on_event=events.append)
        assert result.ok
        steps = [e for e in events if e.kind == "step"]
        start = next(e for e in events if e.kind == "cycle_start").time_s
        end = next(e for e in events if e.kind == "cycle_done").time_s
        gripper_s = Player(arm).gripper_travel_s()
        # 39 steps of 0.1 s as recorded, plus the gripper's travel at the change
        assert end - start == pytest.approx(3.9 + gripper_s, abs=0.15)
        assert len(steps) == 39


def test_the_play_command(tmp_path: Path, px100, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from handteach.cli import main
    from handteach.teach.store import write_demonstration

    path = write_demonstration(tmp_path / "line.mcap", _line_demo(px100, 12))
    assert main(["play", str(path), "--device", "sim", "--loop", "2", "--timing", "fixed", "--step-time", "0.2",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["cycles_done"] == 2 and out["steps"] == 12
    assert out["max_step_error_rad"] <= 1e-2
    np.testing.assert_allclose(out["final_q_rad"], _line_demo(px100, 12).steps[-1].q_rad, atol=1e-2)
    assert main(["play", str(tmp_path / "missing.mcap")]) == 2
    assert "no demonstration" in capsys.readouterr().err
