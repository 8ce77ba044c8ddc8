"""The GESTURE tile: the hand's gesture and its confidence, computed on the control thread and
passed through the control status; held gestures come out as the control worker's events."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from handteach.gui.mode_indicator import BLUE, GREEN, GREY, IndicatorState, ModeIndicator  # noqa: E402
from handteach.hand.landmarks import HandObservation  # noqa: E402


def test_gesture_tile_shows_the_gesture_its_confidence_and_when_it_is_held(qtbot) -> None:
    indicator = ModeIndicator()
    qtbot.addWidget(indicator)
    tile = indicator.gesture
    assert (tile.value, tile.color) == ("—", GREY)
    indicator.set_state(IndicatorState(tracking_ok=True, gesture="thumbs_up", gesture_confidence=0.93))
    assert (tile.value, tile.hint, tile.color) == ("THUMBS UP", "93%", BLUE)
    indicator.set_state(IndicatorState(tracking_ok=True, gesture="thumbs_up", gesture_confidence=0.95,
                                       gesture_held=True))
    assert (tile.hint, tile.color) == ("95% · held", GREEN)
    indicator.set_state(IndicatorState(tracking_ok=True, gesture="fingers_3", gesture_confidence=0.8))
    assert tile.value == "3 FINGERS"
    # the teaching poses are shown in grey: the open hand steers the arm, it is no command
    indicator.set_state(IndicatorState(tracking_ok=True, gesture="open_palm", gesture_confidence=0.9,
                                       gesture_held=True))
    assert (tile.value, tile.color) == ("OPEN PALM", GREY) and "teaching pose" in tile.toolTip()
    # a lost hand shows no gesture, whatever the last status said
    indicator.set_state(IndicatorState(tracking_ok=False, gesture="thumbs_up", gesture_confidence=0.9))
    assert tile.value == "—"


def test_window_tile_shows_the_demo_hand_s_open_palm(main_window, qtbot) -> None:
    w = main_window
    w.start_source("demo")
    qtbot.waitUntil(lambda: w.mode_indicator.gesture.value == "OPEN PALM", timeout=40000)
    assert w.mode_indicator.gesture.color == GREY and "%" in w.mode_indicator.gesture.hint


def _observation(label: str, t: float, index: int) -> HandObservation:
    from handteach.tracking.gesture_poses import gesture_skeleton_m

    world_m = gesture_skeleton_m(label)
    image_px = world_m * 1500.0 + np.array([320.0, 240.0, 0.0])
    return HandObservation(image_px, world_m, "Right", 1.0, t, (640, 480), index)


def test_a_held_thumbs_up_fires_once_from_the_control_worker(main_window, qtbot) -> None:
    """Observations reach the control thread as a tracking worker gives them: a fist, then a
    thumbs up held for a second. The status carries the gesture; one event fires, 0.5 s in."""
    w = main_window
    from handteach.hand.gesture_hold import GestureEvent

    fired: list[GestureEvent] = []
    w.control_worker.gesture_fired.connect(fired.append)
    t0 = time.monotonic()
    frames = [("fist", k / 30.0) for k in range(18)] + [("thumbs_up", 0.6 + k / 30.0) for k in range(30)]
    for index, (label, dt) in enumerate(frames):
        w.control_worker.submit_observation(_observation(label, t0 + dt, index), t0 + dt)
        qtbot.wait(30)
    qtbot.waitUntil(lambda: w._control.gesture == "thumbs_up" and w._control.gesture_held, timeout=5000)
    names = [e.name for e in fired]
    assert names == ["thumbs_up"]     # the fist was there from the first frame: it never changed into one
    event = fired[0]
    assert event.time_s - event.started_s == pytest.approx(0.5, abs=0.04)
    w.control_worker.submit_observation(None, time.monotonic())
    qtbot.waitUntil(lambda: w._control.gesture is None, timeout=5000)
