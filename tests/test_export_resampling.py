"""The export puts a recording whose measured rate is off its nominal one onto the fps grid and
says so (summary notes, ``resampling`` in the JSON summary and in the data set's own account), or
refuses it naming the recording and its rates; it never writes timestamps off the grid."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dataset_checks import check_dataset
from handteach.cli import main
from handteach.hand.landmarks import HandObservation, Landmark
from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep, RecordedObservation
from handteach.teach.store import DemoLibrary, read_demonstration, write_demonstration


def _teaching_hand(capture_s: float) -> HandObservation:
    image_px = np.zeros((21, 3))
    image_px[Landmark.MIDDLE_MCP, 1] = 200.0
    image_px[Landmark.MIDDLE_TIP, 1] = 100.0
    image_px[[Landmark.RING_TIP, Landmark.PINKY_TIP], 1] = 260.0
    return HandObservation(image_px, np.zeros((21, 3)), "Right", 0.9, capture_s, (640, 480), 0)


def _recording(profile, rng, nominal_hz: float, fraction: float, n: int, gap_s: float = 0.0) -> Demonstration:
    """A source promising nominal_hz that delivered `fraction` of its frames (jittered); the arm's
    measured state lags the command."""
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now", source="webcam:0",
                                  nominal_rate_hz=nominal_hz))
    times = np.arange(n) / (fraction * nominal_hz) + rng.normal(0, 0.05 / nominal_hz, n)
    times = np.maximum.accumulate(np.clip(times - times[0], 0, None))
    if gap_s:
        times[n // 2:] += gap_s
    q = profile.home_rad.copy()
    measured = q.copy()
    for k, t in enumerate(times):
        q = np.clip(q + rng.normal(0, 0.03, profile.dof), profile.lower_rad, profile.upper_rad)
        measured = measured + 0.5 * (q - measured)
        demo.append(DemoStep(float(t), q.copy(), bool(k % 25 > 12), measured.copy(),
                             profile.gripper.open_width_m))
        demo.observations.append(RecordedObservation(float(t), _teaching_hand(500.0 + t)))
    if gap_s:    # the hand stayed in view across the gap: a stalled tracker, not a pause
        t_mid = 0.5 * (times[n // 2 - 1] + times[n // 2])
        demo.observations.append(RecordedObservation(t_mid, _teaching_hand(500.0 + t_mid)))
        demo.observations.sort(key=lambda o: o.t_s)
    return demo


@pytest.mark.parametrize("seed", range(3))
def test_a_half_rate_recording_is_resampled_onto_the_grid_and_says_so(seed, tmp_path, capsys):
    profile = load_profile("px100")
    rng = np.random.default_rng(seed)
    nominal = float(rng.choice([25.0, 30.0, 60.0]))
    fps = int(rng.choice([15, 30, 50]))
    library = DemoLibrary()
    write_demonstration(library.path_of("half"), _recording(profile, rng, nominal, 0.5, int(rng.integers(50, 120))))
    write_demonstration(library.path_of("steady"), _recording(profile, rng, nominal, 1.0, int(rng.integers(50, 120))))
    assert read_demonstration(library.path_of("half")).integrity().rate_off

    out = tmp_path / "set"
    code = main(["export", "half", "steady", "--out", str(out), "--fps", str(fps), "--camera", "none", "--json"])
    text = capsys.readouterr().out
    assert code == 0, text
    summary = json.loads(text)
    demos = [read_demonstration(library.path_of(n)) for n in ("half", "steady")]
    # the data set reopens by every reader rule: timestamps exactly frame_index / fps, the
    # command in force at each frame time, the hand, the statistics
    read = check_dataset(out, demos, fps, camera=False,
                         gripper_widths_m=(profile.gripper.open_width_m, profile.gripper.closed_width_m))
    data = read["data"]
    assert np.array_equal(data["timestamp"], (data["frame_index"] / fps).astype(np.float32))
    # each frame took its command from the newest step at or before its time
    for episode, demo in zip(read["episodes"], demos, strict=True):
        rows = slice(episode["dataset_from_index"], episode["dataset_to_index"])
        t0 = demo.steps[0].t_s
        step_t = data["teleop.step_time_s"][rows] - t0
        frame_t = data["frame_index"][rows] / fps
        assert np.all(step_t <= frame_t + 1e-4)

    half, steady = summary["resampling"]
    assert half["name"] == "half" and half["rate_off"] and half["nominal_rate_hz"] == nominal
    assert half["measured_rate_hz"] == pytest.approx(0.5 * nominal, rel=0.1)
    assert half["frames_per_step"] == pytest.approx(fps / half["measured_rate_hz"], rel=0.1)
    assert not steady["rate_off"]
    notes = [n for n in summary["notes"] if "resampled" in n]
    assert len(notes) == 1 and notes[0].startswith("half:") and f"{fps} fps grid" in notes[0]
    assert f"nominal {nominal:.1f} Hz" in notes[0]
    # the data set keeps the same account
    account = json.loads((out / "meta" / "handteach_export.json").read_text())
    assert account["fps"] == fps and [e["name"] for e in account["episodes"]] == ["half", "steady"]
    assert account["episodes"][0]["rate_off"] and all(e["resampled"] for e in account["episodes"])


def test_a_half_rate_recording_that_cannot_be_resampled_is_refused_with_its_rates(tmp_path, capsys):
    profile = load_profile("px100")
    rng = np.random.default_rng(11)
    library = DemoLibrary()
    write_demonstration(library.path_of("stalled"), _recording(profile, rng, 30.0, 0.5, 80, gap_s=0.9))
    out = tmp_path / "set"
    code = main(["export", "stalled", "--out", str(out), "--camera", "none"])
    text = capsys.readouterr().out
    assert code == 2 and not out.exists()
    assert "stalled (measured" in text and "nominal 30.0 Hz" in text and "gap" in text
    assert "nothing was written" in text
