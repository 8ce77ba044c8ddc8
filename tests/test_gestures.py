"""Gestures from the 21 landmarks: each gesture on crafted hands, the labelled sets, the hold and
refire rules with timestamps, and no program gesture in five minutes of the demo hand's teaching."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from handteach.hand.features import activation_pose
from handteach.hand.gesture_hold import GestureTracker
from handteach.hand.gestures import (
    CLASSES,
    COUNT_ALIASES,
    GESTURE_NAMES,
    PROGRAM_GESTURES,
    GestureClassifier,
    GestureResult,
    classify_gesture,
    classify_points,
)
from handteach.hand.landmarks import HandObservation
from handteach.tracking.demo_hand import DemoHand, hand_skeleton_m
from handteach.tracking.gesture_poses import gesture_skeleton_m, labelled_hands

FPS = 30.0


def _turned(points: np.ndarray, roll_deg: float) -> np.ndarray:
    a = math.radians(roll_deg)
    R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return points @ R.T


def _observation(world_m: np.ndarray, handedness: str = "Right", t: float = 0.0) -> HandObservation:
    image_px = world_m * 1500.0 + np.array([320.0, 240.0, 0.0])
    return HandObservation(image_px, world_m, handedness, 1.0, t, (640, 480))


# -- each gesture on crafted hands ---------------------------------------------------------------
@pytest.mark.parametrize("label", CLASSES)
@pytest.mark.parametrize("size", [0.7, 1.0, 1.4])
@pytest.mark.parametrize("roll_deg", [-30.0, 0.0, 30.0])
@pytest.mark.parametrize("mirrored", [False, True])
def test_each_gesture_whatever_the_size_rotation_and_hand(label: str, size: float, roll_deg: float,
                                                          mirrored: bool) -> None:
    points = _turned(gesture_skeleton_m(label), roll_deg) * size
    if mirrored:
        points[:, 0] = -points[:, 0]
    handedness = "Left" if mirrored else "Right"
    result = classify_gesture(_observation(points, handedness))
    assert result.best == label and result.confidence > 0.8
    assert result.handedness == handedness and result.frame == "world"
    alias = COUNT_ALIASES.get(label)
    assert set(result.names) == {label} | ({alias} if alias else set())
    # the same hand read from its image landmarks only (pixels, a scale of its own)
    assert classify_points(points * 2000.0, handedness, frame="image").best == label


def test_confidences_cover_every_name_and_the_aliases_agree() -> None:
    result = classify_gesture(_observation(gesture_skeleton_m("victory")))
    assert set(result.confidences) == set(GESTURE_NAMES)
    assert all(0.0 <= v <= 1.0 for v in result.confidences.values())
    assert result.confidences["fingers_2"] == result.confidences["victory"]
    pointing = classify_gesture(_observation(gesture_skeleton_m("pointing")))
    assert pointing.names == ("pointing", "fingers_1")
    # at most one of the exclusive classes can pass one half
    assert sum(pointing.confidences[c] for c in CLASSES) <= 1.0 + 1e-9


def test_thumbs_up_and_down_read_the_picture_s_up() -> None:
    up = gesture_skeleton_m("thumbs_up")
    assert classify_gesture(_observation(up)).best == "thumbs_up"
    # the same hand turned over is a thumbs down; turned sideways (90°) it is neither, but a fist
    assert classify_gesture(_observation(_turned(up, 180.0))).best == "thumbs_down"
    assert classify_gesture(_observation(_turned(up, 90.0))).best == "fist"
    # beyond the cone (50°) no thumbs up; within the 30° of the goals still one
    assert classify_gesture(_observation(_turned(up, 40.0))).best == "thumbs_up"
    assert classify_gesture(_observation(_turned(up, 65.0))).best == "fist"


def test_teaching_poses_the_open_hand_is_open_palm_and_the_activation_pose() -> None:
    """The demo hand's own poses: the open hand (fingers up) is open_palm, the live loop's
    activation pose; the pinch (the gripper) and the thumb-and-index "controls off" pose are no
    gesture; none of them is a program gesture."""
    open_hand = hand_skeleton_m(pinch=0.0, activation=1.0)
    result = classify_gesture(_observation(open_hand))
    assert result.best == "open_palm" and activation_pose(_observation(open_hand).image_px)
    pinch = classify_gesture(_observation(hand_skeleton_m(pinch=1.0, activation=1.0)))
    assert pinch.best is None and pinch.digits is not None and pinch.digits.pinch > 0.9
    off = classify_gesture(_observation(hand_skeleton_m(pinch=0.0, activation=0.0)))
    assert off.best is None
    assert "open_palm" not in PROGRAM_GESTURES and "fist" not in PROGRAM_GESTURES


def test_no_hand_or_an_invalid_one_gives_no_result() -> None:
    classifier = GestureClassifier()
    assert classifier.classify(None) is None
    bad = _observation(gesture_skeleton_m("fist"))
    bad = HandObservation(np.full((21, 3), np.nan), bad.world_m, "Right", 1.0, 0.0, (640, 480))
    assert classifier.classify(bad) is None
    # world landmarks all at one point (a source without them): the image landmarks are read
    flat = _observation(gesture_skeleton_m("pointing"))
    flat = HandObservation(flat.image_px, np.zeros((21, 3)), "Right", 1.0, 0.0, (640, 480))
    result = classifier.classify(flat)
    assert result is not None and result.frame == "image" and result.best == "pointing"


# -- the labelled sets ---------------------------------------------------------------------------
@pytest.mark.parametrize("source", ["demo", "vr"])
def test_labelled_sets_accuracy_and_confusion(source: str) -> None:
    """The goal: ≥ 95 % correct, ≤ 1 % confused with another program gesture, on the demo hand's
    and the headset's joint sets (sizes 0.75–1.3, rolls ±30°, half of them left hands)."""
    hands = labelled_hands(source, per_label=40, seed=3)
    assert len(hands) == 40 * len(CLASSES)
    assert {h.mirrored for h in hands} == {False, True} and max(abs(h.roll_deg) for h in hands) == 30.0
    correct = confused = 0
    wrong: Counter[tuple[str, str | None]] = Counter()
    for hand in hands:
        result = classify_gesture(hand.observation)
        assert result.handedness == ("Left" if hand.mirrored else "Right")
        if result.best == hand.label:
            correct += 1
            assert set(result.names) == hand.names
        else:
            wrong[(hand.label, result.best)] += 1
            confused += result.best in PROGRAM_GESTURES
    assert correct / len(hands) >= 0.95, wrong
    assert confused / len(hands) <= 0.01, wrong


# -- hold and refire -----------------------------------------------------------------------------
def _result(name: str | None, t: float) -> GestureResult | None:
    if name is None:
        return None
    confidences = dict.fromkeys(GESTURE_NAMES, 0.0)
    confidences[name] = 0.9
    if name in COUNT_ALIASES:
        confidences[COUNT_ALIASES[name]] = 0.9
    return GestureResult(name, 0.9, confidences, "Right", t)


def _play(tracker: GestureTracker, timeline: list[tuple[float, float, str | None]],
          fps: float = FPS) -> list[tuple[str, float]]:
    """Frames at fps over (start, end, shown) spans; the events as (name, time)."""
    events: list[tuple[str, float]] = []
    for start, end, name in timeline:
        for k in range(round((end - start) * fps)):
            t = start + k / fps
            events += [(e.name, round(e.time_s, 3)) for e in tracker.update(t, _result(name, t))]
    return events


def test_a_gesture_fires_once_after_its_hold_and_only_after_something_else() -> None:
    tracker = GestureTracker(hold_s=0.5)
    events = _play(tracker, [(0.0, 1.0, None), (1.0, 3.0, "thumbs_up")])
    # fired on the first frame at or past 0.5 s of holding; held for 2 s it fires once
    assert events == [("thumbs_up", 1.5)]
    # a different gesture fires on its own, then the first again after the change
    events = _play(tracker, [(3.0, 4.0, "victory"), (4.0, 5.0, "thumbs_up")])
    assert events == [("victory", 3.5), ("fingers_2", 3.5), ("thumbs_up", 4.5)]


def test_too_short_a_hold_fires_nothing() -> None:
    tracker = GestureTracker(hold_s=0.5)
    assert _play(tracker, [(0.0, 0.5, None), (0.5, 0.9, "pointing"), (0.9, 1.5, None),
                           (1.5, 1.9, "pointing")]) == []


def test_a_hand_already_showing_the_gesture_when_tracking_starts_must_change_first() -> None:
    tracker = GestureTracker()
    assert _play(tracker, [(0.0, 3.0, "thumbs_up")]) == []
    assert _play(tracker, [(3.0, 4.0, "fist"), (4.0, 5.0, "thumbs_up")]) == [("fist", 3.5), ("thumbs_up", 4.5)]


def test_a_short_loss_of_the_hand_neither_resets_the_hold_nor_refires() -> None:
    tracker = GestureTracker(hold_s=0.5, gap_s=0.25)
    # lost for 0.2 s in the middle of the hold: the hold counts on through it
    events = _play(tracker, [(0.0, 0.5, None), (0.5, 0.8, "pointing"), (0.8, 1.0, None), (1.0, 1.5, "pointing")])
    assert events == [("pointing", 1.0), ("fingers_1", 1.0)]
    # held on, lost for 0.2 s, back: the same run, no second event; a frame read as another
    # gesture inside the tolerance neither
    assert _play(tracker, [(1.5, 2.0, "pointing"), (2.0, 2.2, None), (2.2, 3.0, "pointing"),
                           (3.0, 3.1, "victory"), (3.1, 4.0, "pointing")]) == []
    # lost for longer than the tolerance: that was something else; held again, it fires again
    assert _play(tracker, [(4.0, 4.5, None), (4.5, 5.5, "pointing")]) == [("pointing", 5.0), ("fingers_1", 5.0)]


def test_hold_time_is_capture_time_whatever_the_frame_rate() -> None:
    for fps in (10.0, 30.0, 60.0):
        tracker = GestureTracker(hold_s=0.5)
        events = _play(tracker, [(0.0, 0.2, None), (0.2, 1.5, "fingers_3")], fps=fps)
        assert len(events) == 1 and events[0][1] == pytest.approx(0.7, abs=1.0 / fps + 1e-9)
    tracker = GestureTracker()
    tracker.update(10.0, None)
    assert tracker.update(10.2, _result("fist", 10.2)) == []
    assert tracker.holding() == {"fist": 0.0}
    # an older frame (a new source's clock) starts afresh: nothing armed, nothing held
    assert tracker.update(1.0, _result("fist", 1.0)) == [] and tracker.update(1.6, _result("fist", 1.6)) == []
    with pytest.raises(ValueError):
        GestureTracker(hold_s=-1.0)


# -- an ordinary teaching session ----------------------------------------------------------------
def _fired_over(act, seconds: float = 300.0) -> tuple[Counter[str], Counter[str | None]]:  # type: ignore[no-untyped-def]
    """The act looped for ``seconds`` of simulated time at 30 fps: events and per-frame bests."""
    classifier, tracker = GestureClassifier(), GestureTracker()
    fired: Counter[str] = Counter()
    best: Counter[str | None] = Counter()
    for k in range(int(seconds * FPS)):
        t = k / FPS
        result = classifier.classify(act.observation_at(t % act.duration_s, t, k))
        best[None if result is None else result.best] += 1
        fired.update(e.name for e in tracker.update(t, result))
    return fired, best


def test_five_minutes_of_the_demo_hand_s_pick_and_place_fire_no_program_gesture() -> None:
    """The Seed-B act (fist lead-in, fingers up, pinches, the fist that lets go) looped for
    5 minutes: the open hand steers and fires open_palm each time it comes up after the fist;
    the act makes no program gesture, on purpose or otherwise."""
    fired, best = _fired_over(DemoHand())
    assert not set(fired) & set(PROGRAM_GESTURES), fired
    assert set(best) <= {None, "open_palm"}
    assert fired["open_palm"] >= 300.0 / DemoHand().duration_s - 1


def test_five_minutes_of_the_cartesian_act_fire_no_program_gesture() -> None:
    from handteach.mapping.workspace import WorkspaceTransform
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.tracking.cartesian_demo_hand import pick_and_place_act

    profile = load_profile("panda")
    act = pick_and_place_act(RobotModel(profile), load_scene(profile.default_scene), profile.home_rad,
                             WorkspaceTransform(), fit_in_view=True, return_to_start=True)
    fired, _ = _fired_over(act)
    assert not set(fired) & set(PROGRAM_GESTURES), fired



def test_bench_section_reports_accuracy_confusion_and_cost(capsys, shared_data) -> None:
    """``handteach bench --only gestures --quick --json``: the labelled sets' figures, the photo, the
    act's program gestures and the classifier's cost per frame."""
    import json

    from handteach.cli import main

    assert main(["bench", "--only", "gestures", "--quick", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)["gestures"]
    for name in ("demo", "vr", "demo_image_only", "vr_image_only"):
        s = result["sets"][name]
        assert s["hands"] == result["per_label"] * len(CLASSES)
        assert s["accuracy"] >= 0.95 and s["confusion"] <= 0.01
    assert result["real"]["photo"]["best"] == "thumbs_up"
    assert result["act"]["program_fired"] == 0
    assert 0 < result["cost"]["classify_us_median"] < 5000
