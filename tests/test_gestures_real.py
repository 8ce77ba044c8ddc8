"""Gestures on real hands: MediaPipe's landmarks of the shared thumbs-up photo and gesture clip,
and ``handteach track --json``'s gesture counts.

What the clip's frames show was written down by looking at them (frames exported with OpenCV,
cropped around the tracked hand): mediapipe_samples_gesture.mp4 (195 frames, 25 fps) has no
hand MediaPipe finds in frames 0..23; from 24 to 51 a fist rises in front of the face, seen
from its back, the thumb wrapped over the fingers; at 52 the thumb starts to come up (its tip
not yet above the knuckles); from 53 to the end (194) the hand holds a thumbs up, first high in
the picture, then coming towards the camera. The held-out thumbs-up frames are 53..194; 52 is
between the two and not judged.
"""

from __future__ import annotations

import json

import pytest

from handteach import cli
from handteach.hand.gestures import GESTURE_NAMES, PROGRAM_GESTURES, GestureClassifier

CLIP = "mediapipe_samples_gesture.mp4"
PHOTO = "mediapipe_samples_thumb_up.jpg"
FIST_FRAMES = range(24, 52)          # 24..51
THUMBS_UP_FRAMES = range(53, 195)    # 53..194


@pytest.fixture(scope="module")
def clip_results(shared_data):  # type: ignore[no-untyped-def]
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker
    from handteach.tracking.sources import VideoSource

    classifier = GestureClassifier()
    results = {}
    with MediaPipeTracker() as tracker, VideoSource(shared_data / CLIP, paced=False) as source:
        for frame in source:
            results[frame.index] = classifier.classify(tracker.track(frame))
    return results


def test_the_thumbs_up_photo_is_a_thumbs_up(shared_data) -> None:
    import cv2

    from handteach.tracking.mediapipe_tracker import MediaPipeTracker, TrackerConfig

    image = cv2.imread(str(shared_data / PHOTO))
    with MediaPipeTracker(TrackerConfig(static_image_mode=True)) as tracker:
        observation = tracker.track_image(image, 0.0)
    result = GestureClassifier().classify(observation)
    assert result is not None and result.best == "thumbs_up" and result.confidence > 0.8
    assert result.names == ("thumbs_up",)


def test_the_clip_s_thumbs_up_frames_are_thumbs_up_and_its_fist_a_fist(clip_results) -> None:  # type: ignore[no-untyped-def]
    thumbs = [clip_results[i] for i in THUMBS_UP_FRAMES]
    assert all(r is not None for r in thumbs)
    right = sum(r.best == "thumbs_up" for r in thumbs)
    assert right / len(thumbs) >= 0.95, [(i, r.best) for i, r in zip(THUMBS_UP_FRAMES, thumbs, strict=True)
                                         if r.best != "thumbs_up"]
    confused = sum(r.best in PROGRAM_GESTURES and r.best != "thumbs_up" for r in thumbs)
    assert confused == 0
    # the rising fist: a fist (a teaching pose), never a program gesture
    fists = [clip_results[i] for i in FIST_FRAMES if clip_results[i] is not None]
    assert len(fists) >= 25
    assert not any(r.best in PROGRAM_GESTURES for r in fists)
    assert sum(r.best == "fist" for r in fists) / len(fists) >= 0.9
    assert all(clip_results[i] is None for i in range(0, 24))


def test_track_json_reports_gestures_for_an_image(capsys, shared_data) -> None:
    code = cli.main(["track", str(shared_data / PHOTO), "--json"])
    result = json.loads(capsys.readouterr().out)
    assert code == 0
    assert set(result["gestures"]) == set(GESTURE_NAMES)
    assert result["gestures"]["thumbs_up"] == 1 and sum(result["gestures"].values()) == 1
    assert result["gestures_fired"] == []     # one frame is held for no time


def test_track_json_reports_the_clip_s_gestures_and_the_held_thumbs_up(capsys, shared_data) -> None:
    code = cli.main(["track", str(shared_data / CLIP), "--fast", "--json"])
    result = json.loads(capsys.readouterr().out)
    assert code == 0
    gestures = result["gestures"]
    assert gestures["thumbs_up"] >= 0.95 * len(THUMBS_UP_FRAMES)
    assert gestures["fist"] >= 20
    assert not any(gestures[name] for name in PROGRAM_GESTURES if name != "thumbs_up")
    # held: the fist (0.5 s after frame 24) and the thumbs up (0.5 s after frame 53), once each;
    # --fast reads the video's own clock (25 fps)
    fired = {e["name"]: e for e in result["gestures_fired"]}
    assert [e["name"] for e in result["gestures_fired"]] == ["fist", "thumbs_up"]
    assert fired["thumbs_up"]["time_s"] == pytest.approx((53 + 12.5) / 25.0, abs=0.1)
    assert fired["thumbs_up"]["frame"] in range(64, 68)
