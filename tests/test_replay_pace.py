"""A replay keeps the pace it was shown at: a 30 Hz live recording (a step per camera frame) replays
in about its recorded time, where Seed B's fixed 0.6 s a step made it 18x slower; and it does the
task: the cube ends on the destination."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handteach.devices.sim import SimDevice
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.runs.validation import record_demonstration
from handteach.teach.playback import PlaybackEvent, Player
from handteach.teach.store import read_demonstration


def test_a_30_hz_recording_replays_at_its_recorded_pace_and_places_the_cube(tmp_path: Path) -> None:
    profile = load_profile("px100")
    scene = load_scene("seed_b")
    path, _ = record_demonstration(profile, scene, tmp_path, fps=30.0)
    demo = read_demonstration(path)
    intervals = np.diff([step.t_s for step in demo.steps])
    assert len(demo.steps) > 150 and np.median(intervals) < 0.05, "a step per camera frame"

    with SimDevice(profile, scene=scene) as arm:
        events: list[PlaybackEvent] = []
        result = Player(arm).play(demo, on_event=events.append)     # the defaults: the recorded pace
        assert result.ok, result.failed
        start = next(e for e in events if e.kind == "cycle_start").time_s
        end = next(e for e in events if e.kind == "cycle_done").time_s
        replay_s = end - start
        assert replay_s <= 1.3 * demo.duration_s, (replay_s, demo.duration_s)
        assert replay_s >= 0.9 * demo.duration_s, "no faster than shown either"
        np.testing.assert_allclose(arm.state().q_rad, demo.steps[-1].q_rad, atol=2e-2)
        cube = arm.object_pose("cube")[0]
        target = np.asarray(scene.get("destination").position_m, dtype=float)
        assert np.linalg.norm(cube[:2] - target[:2]) <= scene.target_tolerance_m + 0.01, cube

