"""Episode review through the CLI (tag, trim, note, delete-last) never changes the recorded
file; integrity figures are saved with each recording and flag a source at half its rate."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from handteach.cli import main
from handteach.hand.landmarks import HandObservation, Landmark
from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep, RecordedObservation
from handteach.teach.store import DemoLibrary, read_demonstration, write_demonstration


@pytest.fixture(scope="module")
def px100():
    return load_profile("px100")


def _observation(t_s: float, capture_s: float, active: bool = True) -> HandObservation:
    """A hand seen in the activation pose (middle fingertip above its knuckle), or in a fist."""
    image_px = np.zeros((21, 3))
    image_px[Landmark.MIDDLE_MCP, 1] = 200.0
    image_px[Landmark.MIDDLE_TIP, 1] = 100.0 if active else 260.0
    image_px[[Landmark.RING_TIP, Landmark.PINKY_TIP], 1] = 260.0
    return HandObservation(image_px=image_px, world_m=np.zeros((21, 3)), handedness="Right", score=0.9,
                           capture_time_s=capture_s, image_size=(640, 480), frame_index=0)


def _recording(profile, times_s, nominal_hz=None, capture_offsets=None) -> Demonstration:
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now", nominal_rate_hz=nominal_hz))
    rng = np.random.default_rng(len(times_s))
    for k, t in enumerate(times_s):
        demo.append(DemoStep(float(t), np.clip(rng.normal(0, 0.3, profile.dof), profile.lower_rad,
                                               profile.upper_rad), k % 7 == 3))
        capture = 1000.0 + t + (capture_offsets[k] if capture_offsets is not None else 0.0)
        demo.observations.append(RecordedObservation(float(t), _observation(t, capture)))
    return demo


def _cli(capsys, *argv):
    code = main(list(argv))
    return code, capsys.readouterr().out


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_tag_trim_note_never_touch_the_recording(capsys, px100):
    rng = np.random.default_rng(1)
    library = DemoLibrary()
    times = np.cumsum(rng.uniform(0.02, 0.05, 120))
    path = write_demonstration(library.path_of("take"), _recording(px100, times - times[0], 30.0))
    before = _digest(path)
    original = read_demonstration(path)
    start, end = sorted(rng.uniform(0.2, original.duration_s - 0.2, 2))

    assert _cli(capsys, "demos", "tag", "take", "failure")[0] == 0
    assert _cli(capsys, "demos", "trim", "take", "--start", f"{start}", "--end", f"{end}")[0] == 0
    assert _cli(capsys, "demos", "note", "take", "dropped the cube at the end")[0] == 0
    code, out = _cli(capsys, "demos", "show", "take", "--json")
    shown = json.loads(out)
    assert shown["tag"] == "failure" and shown["note"] == "dropped the cube at the end"
    assert shown["trim_s"] == pytest.approx([start, end])
    assert _digest(path) == before                   # the file is byte for byte the one recorded

    demo, review = library.load_reviewed("take")
    t0 = original.steps[0].t_s
    kept = [s for s in original.steps if start - 1e-9 <= s.t_s - t0 <= end + 1e-9]
    assert [s.t_s for s in demo.steps] == [s.t_s for s in kept] and 0 < len(kept) < len(original.steps)
    # the original is recoverable: clearing the trim gives every step back
    assert _cli(capsys, "demos", "trim", "take", "--clear")[0] == 0
    demo, _ = library.load_reviewed("take")
    assert len(demo.steps) == len(original.steps)
    assert np.array_equal(demo.q_array(), original.q_array())
    # the review follows a rename
    assert _cli(capsys, "demos", "rename", "take", "take-2")[0] == 0
    assert library.review("take-2").tag == "failure"


@pytest.mark.parametrize("argv, needle", [
    (("tag", "take", "maybe"), "invalid choice"),
    (("trim", "take", "--start", "5", "--end", "1"), "does not fit"),
    (("trim", "take", "--start", "-1"), "does not fit"),
    (("trim", "take", "--end", "999"), "does not fit"),
    (("tag", "absent", "success"), "no demonstration"),
])
def test_bad_review_input_is_a_clear_error(capsys, px100, argv, needle):
    library = DemoLibrary()
    path = write_demonstration(library.path_of("take"), _recording(px100, np.arange(30) / 30.0))
    before = _digest(path)
    try:
        code = main(["demos", *argv])
    except SystemExit as exc:      # argparse's own refusal of a bad choice
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    assert code == 2 and needle in captured.out + captured.err
    assert _digest(path) == before and library.review("take").trim_s is None


def test_delete_last_moves_the_newest_aside(capsys, px100):
    import os

    library = DemoLibrary()
    for k, name in enumerate(("first", "second", "third")):
        path = write_demonstration(library.path_of(name), _recording(px100, np.arange(10) / 30.0))
        os.utime(path, ns=(10**18 + k * 10**9, 10**18 + k * 10**9))
    library.set_tag("third", "success")
    code, out = _cli(capsys, "demos", "delete-last")
    assert code == 0 and "third" in out
    assert library.names() == ["first", "second"]
    moved = library.deleted_folder / "third.mcap"
    assert len(read_demonstration(moved).steps) == 10       # recoverable
    assert (library.deleted_folder / "third.review.json").is_file()


@pytest.mark.parametrize("seed", range(3))
def test_integrity_flags_a_source_at_half_its_rate(capsys, px100, seed):
    rng = np.random.default_rng(seed)
    nominal = float(rng.choice([15.0, 30.0, 60.0]))
    n = int(rng.integers(60, 200))
    library = DemoLibrary()
    # the camera promised `nominal` fps but delivered every other frame, with jitter
    half = np.arange(n) * (2.0 / nominal) + rng.normal(0, 0.1 / nominal, n)
    half = np.maximum.accumulate(np.clip(half, 0, None))
    gap_at = int(rng.integers(10, n - 10))
    half[gap_at:] += 0.8                    # the tracker stalled for 0.8 s with the hand in view
    offsets = np.zeros(n)
    offsets[n - 5:] = 3.0                   # and the wall clock was set forward near the end
    demo = _recording(px100, half, nominal, offsets)
    for k in range(n - 1):                  # the hand was seen all along: observations in the gap
        if k == gap_at - 1:
            t_mid = 0.5 * (half[k] + half[k + 1])
            demo.observations.append(RecordedObservation(t_mid, _observation(t_mid, 1000.0 + t_mid)))
    demo.observations.sort(key=lambda o: o.t_s)
    write_demonstration(library.path_of("slow"), demo)
    write_demonstration(library.path_of("fine"), _recording(px100, np.arange(n) / nominal, nominal))

    saved = read_demonstration(library.path_of("slow"))
    assert saved.saved_integrity is not None            # stated in the file at save
    integrity = saved.integrity()
    expected_rate = (n - 1) / (half[-1] - half[0])
    assert integrity.measured_rate_hz == pytest.approx(expected_rate)
    assert integrity.rate_error == pytest.approx(expected_rate / nominal - 1)
    assert integrity.rate_off and integrity.nominal_rate_hz == nominal
    assert integrity.longest_gap_s == pytest.approx(half[gap_at] - half[gap_at - 1])
    assert integrity.clock_jumps == 1 and integrity.largest_clock_jump_s == pytest.approx(3.0, abs=0.05)

    code, out = _cli(capsys, "demos", "list", "--json")
    entries = {e["name"]: e for e in json.loads(out)}
    assert entries["slow"]["flags"] and "nominal" in entries["slow"]["flags"][0]
    assert entries["fine"]["flags"] == [] and not entries["fine"]["integrity"]["rate_off"]
    code, out = _cli(capsys, "demos", "list")
    slow_line = next(line for line in out.splitlines() if "slow" in line)
    assert "!" in slow_line and "Hz" in slow_line


def test_export_honours_tags_trims_and_integrity(capsys, px100, tmp_path):
    library = DemoLibrary()
    rng = np.random.default_rng(5)
    for name in ("good", "bad", "gappy"):
        times = np.arange(int(rng.integers(60, 90))) / 30.0
        if name == "gappy":
            times[40:] += 1.0                 # a second without a step, the hand in view
        demo = _recording(px100, times, 30.0)
        if name == "gappy":
            t_mid = 0.5 * (times[39] + times[40])
            demo.observations.append(RecordedObservation(t_mid, _observation(t_mid, 1000.0 + t_mid)))
            demo.observations.sort(key=lambda o: o.t_s)
        write_demonstration(library.path_of(name), demo)
    library.set_tag("good", "success")
    library.set_tag("bad", "failure")

    def export(*argv):
        out = tmp_path / f"set-{len(list(tmp_path.iterdir()))}"
        code, text = _cli(capsys, "export", *argv, "--out", str(out), "--camera", "none", "--json")
        return code, (json.loads(text) if code == 0 else text), out

    code, result, _ = export("good", "bad")
    assert code == 0 and result["episodes"] == 1 and result["left_out_failures"] == ["bad"]
    code, result, _ = export("good", "bad", "--include-failures")
    assert code == 0 and result["episodes"] == 2
    frames_whole = result["frames"]
    # a trim shortens the exported episode; the file keeps every step
    duration = read_demonstration(library.path_of("good")).duration_s
    library.set_trim("good", 0.5, duration - 0.5)
    code, result, _ = export("good", "bad", "--include-failures")
    assert code == 0 and result["frames"] < frames_whole
    code, text, out = export("bad")
    assert code == 2 and "tagged failure" in text and not out.exists()
    # a gap with the hand in view: refused with the reason, nothing written
    code, text, out = export("good", "gappy")
    assert code == 2 and "gappy" in text and "gap" in text and not out.exists()
    # trimmed to the part before the gap it exports
    library.set_trim("gappy", 0.0, 39 / 30.0)
    code, result, _ = export("good", "gappy")
    assert code == 0 and result["episodes"] == 2


def test_a_pause_with_the_hand_let_go_is_no_gap(px100):
    """Steps stop while the operator holds a fist (control paused): that is no gap."""
    library = DemoLibrary()
    times = np.arange(90) / 30.0
    times[45:] += 2.0
    demo = _recording(px100, times, 30.0)
    for k in range(1, 20):                  # the hand stays in view, in a fist, during the pause
        t = times[44] + k * 0.1
        demo.observations.append(RecordedObservation(t, _observation(t, 1000.0 + t, active=False)))
    demo.observations.sort(key=lambda o: o.t_s)
    write_demonstration(library.path_of("paused"), demo)
    integrity = read_demonstration(library.path_of("paused")).integrity()
    assert integrity.longest_gap_s < 0.1            # the 2 s pause is not counted
    assert integrity.clock_jumps == 0
    assert integrity.measured_rate_hz == pytest.approx(30.0) and not integrity.rate_off
    # the same pause with the hand still teaching (tracker stalled) is the gap
    demo.observations = [o for o in demo.observations if o.t_s in set(times.tolist())]
    for k in range(1, 20):
        t = times[44] + k * 0.1
        demo.observations.append(RecordedObservation(t, _observation(t, 1000.0 + t, active=True)))
    demo.observations.sort(key=lambda o: o.t_s)
    write_demonstration(library.path_of("stalled"), demo)
    stalled = read_demonstration(library.path_of("stalled")).integrity()
    assert stalled.longest_gap_s == pytest.approx(times[45] - times[44])
    assert stalled.gap_at_s == pytest.approx(times[44])
