"""Benchmark ``gestures``: the classifier on the labelled sets, on real hands, and its cost.

1. Accuracy and confusion on the labelled hands (``tracking.gesture_poses``): the demo hand's
   skeleton and the headset's joint sets, every gesture class, sizes 0.75–1.3, rolls ±30°, half
   left hands; read from their world landmarks (as the app does) and, apart, from the image
   landmarks alone. Correct: the best gesture is the label. Confused: the best gesture is another
   program gesture (a command the operator did not give); missed: no gesture or a teaching pose.
2. The real thumbs up: the shared photo, and the gesture clip's thumbs-up frames (53..194, see
   tests/test_gestures_real.py), through MediaPipe.
3. The demo hand's pick-and-place act looped for 5 minutes of simulated time: held gestures
   fired, program gestures among them.
4. Cost: the classifier per frame (median of single calls, µs) and the held-gesture tracker's
   update, on the demo hand's observations.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from typing import Any

import numpy as np

PER_LABEL = 60
QUICK_PER_LABEL = 10
CLIP = "mediapipe_samples_gesture.mp4"
PHOTO = "mediapipe_samples_thumb_up.jpg"
CLIP_THUMBS_UP = range(53, 195)
ACT_S = 300.0


def _score(hands: list[Any], image_only: bool) -> dict[str, Any]:
    from handteach.hand.gestures import PROGRAM_GESTURES, classify_gesture, classify_points

    correct = confused = 0
    per_label: dict[str, list[int]] = {}
    mistakes: Counter[str] = Counter()
    for hand in hands:
        obs = hand.observation
        result = (classify_points(obs.image_px, obs.handedness, frame="image") if image_only
                  else classify_gesture(obs))
        row = per_label.setdefault(hand.label, [0, 0])
        row[1] += 1
        if result.best == hand.label:
            correct += 1
            row[0] += 1
        else:
            mistakes[f"{hand.label}->{result.best}"] += 1
            confused += result.best in PROGRAM_GESTURES
    n = len(hands)
    return {"hands": n, "correct": correct, "accuracy": correct / n, "confused": confused,
            "confusion": confused / n, "per_label": {k: v[0] / v[1] for k, v in per_label.items()},
            "mistakes": dict(mistakes.most_common(5))}


def _real(quick: bool) -> dict[str, Any]:
    import cv2

    from handteach.hand.gestures import PROGRAM_GESTURES, GestureClassifier
    from handteach.paths import shared_data_path
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker, TrackerConfig
    from handteach.tracking.sources import VideoSource

    data = shared_data_path()
    classifier = GestureClassifier()
    out: dict[str, Any] = {}
    if not (data / PHOTO).is_file():
        return {"skipped": f"reference data not found at {data}"}
    with MediaPipeTracker(TrackerConfig(static_image_mode=True)) as tracker:
        photo = classifier.classify(tracker.track_image(cv2.imread(str(data / PHOTO)), 0.0))
    out["photo"] = {"best": None if photo is None else photo.best,
                    "confidence": None if photo is None else round(photo.confidence, 3)}
    if quick or not (data / CLIP).is_file():
        return out
    bests: dict[int, str | None] = {}
    with MediaPipeTracker() as tracker, VideoSource(data / CLIP, paced=False) as source:
        for frame in source:
            result = classifier.classify(tracker.track(frame))
            bests[frame.index] = None if result is None else result.best
    judged = [bests.get(i) for i in CLIP_THUMBS_UP]
    out["clip_thumbs_up"] = {"frames": len(judged), "thumbs_up": sum(b == "thumbs_up" for b in judged),
                             "confused": sum(b in PROGRAM_GESTURES and b != "thumbs_up" for b in judged)}
    return out


def _act(seconds: float) -> dict[str, Any]:
    from handteach.hand.gesture_hold import GestureTracker
    from handteach.hand.gestures import PROGRAM_GESTURES, GestureClassifier
    from handteach.tracking.demo_hand import DemoHand

    hand, classifier, tracker = DemoHand(), GestureClassifier(), GestureTracker()
    fired: Counter[str] = Counter()
    fps = 30.0
    for k in range(int(seconds * fps)):
        t = k / fps
        fired.update(e.name for e in tracker.update(t, classifier.classify(hand.observation_at(t % hand.duration_s,
                                                                                                 t, k))))
    return {"seconds": seconds, "fired": dict(fired),
            "program_fired": sum(n for name, n in fired.items() if name in PROGRAM_GESTURES)}


def _cost(repeats: int) -> dict[str, Any]:
    from handteach.hand.gesture_hold import GestureTracker
    from handteach.hand.gestures import classify_gesture
    from handteach.tracking.demo_hand import DemoHand

    hand = DemoHand()
    observations = [hand.observation_at(t, t) for t in np.linspace(0.0, hand.duration_s, 50)]
    observations = [o for o in observations if o is not None]
    classify_us: list[float] = []
    update_us: list[float] = []
    tracker = GestureTracker()
    for r in range(repeats):
        for i, obs in enumerate(observations):
            t0 = time.perf_counter()
            result = classify_gesture(obs)
            t1 = time.perf_counter()
            tracker.update(r * hand.duration_s + i / 30.0, result)
            t2 = time.perf_counter()
            classify_us.append((t1 - t0) * 1e6)
            update_us.append((t2 - t1) * 1e6)
    return {"frames": len(classify_us), "classify_us_median": float(np.median(classify_us)),
            "classify_us_p90": float(np.percentile(classify_us, 90)),
            "tracker_update_us_median": float(np.median(update_us))}


def run(options: argparse.Namespace) -> dict[str, Any]:
    from handteach.tracking.gesture_poses import labelled_hands

    quick = bool(getattr(options, "quick", False))
    per_label = QUICK_PER_LABEL if quick else PER_LABEL
    sets: dict[str, Any] = {}
    for source in ("demo", "vr"):
        hands = labelled_hands(source, per_label=per_label, seed=11)
        sets[source] = _score(hands, image_only=False)
        sets[f"{source}_image_only"] = _score(hands, image_only=True)
    return {"per_label": per_label, "sets": sets, "real": _real(quick),
            "act": _act(30.0 if quick else ACT_S), "cost": _cost(4 if quick else 40)}


def table(result: dict[str, Any]) -> str:
    lines = [f"labelled hands, {result['per_label']} per gesture class (sizes 0.75-1.3, rolls ±30°, half left)",
             f"  {'set':<16} {'hands':>6} {'correct':>8} {'confused':>9}  worst class"]
    for name, s in result["sets"].items():
        worst = min(s["per_label"].items(), key=lambda kv: kv[1])
        lines.append(f"  {name:<16} {s['hands']:>6} {s['accuracy']:>7.1%} {s['confusion']:>8.1%}   "
                     f"{worst[0]} {worst[1]:.0%}")
    real = result["real"]
    if "skipped" in real:
        lines.append(f"real hands: skipped ({real['skipped']})")
    else:
        photo = real["photo"]
        lines.append(f"real: thumbs-up photo -> {photo['best']} ({photo['confidence']})")
        clip = real.get("clip_thumbs_up")
        if clip:
            lines.append(f"real: gesture clip's thumbs-up frames {clip['thumbs_up']}/{clip['frames']} thumbs up, "
                         f"{clip['confused']} confused")
    act = result["act"]
    lines.append(f"demo act looped {act['seconds']:.0f} s: program gestures fired {act['program_fired']} "
                 f"(all fired: {act['fired'] or 'none'})")
    cost = result["cost"]
    lines.append(f"cost: classifier {cost['classify_us_median']:.0f} µs a frame (median, p90 "
                 f"{cost['classify_us_p90']:.0f}), hold tracker {cost['tracker_update_us_median']:.0f} µs "
                 f"({cost['frames']} frames)")
    return "\n".join(lines)
