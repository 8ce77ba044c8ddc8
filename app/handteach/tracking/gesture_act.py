"""The demo hand making gestures: an act of held poses, a director that shows the next gesture of
a list whenever a program starts waiting, and a feed that turns a source's hands into held-gesture
events.

:class:`GestureAct` is a demo hand (anything :class:`~handteach.tracking.sources.DemoSource`
plays: ``observation_at``, ``image_state_at``, ``render``, ``duration_s``) that holds a sequence
of poses from :mod:`handteach.tracking.gesture_poses`, each for a while; ``None`` is a hand out of
view. :func:`show_gesture_act` is the act a director plays for one gesture: a fist first (so the
held-gesture tracker sees something else before it, its "change first" rule), the gesture held
long enough to fire, then the fist again, held until the next direction.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from handteach.hand.gesture_hold import DEFAULT_GAP_S, DEFAULT_HOLD_S, GestureEvent, GestureTracker
from handteach.hand.gestures import GestureClassifier
from handteach.hand.landmarks import HandObservation, Landmark
from handteach.tracking.demo_hand import DemoHandState, render_demo_frame
from handteach.tracking.gesture_poses import POSES, gesture_skeleton_m

REST_POSE = "fist"
LEAD_S = 0.6             # the fist before a gesture: longer than the tracker's gap tolerance
SHOW_S = 1.5             # the gesture: three times the tracker's hold
FOREVER_S = 24 * 3600.0  # the rest after it, until the next direction


class GestureAct:
    """A demo hand holding each pose of ``sequence`` [(gesture class or None, seconds)] in turn."""

    def __init__(self, sequence: Sequence[tuple[str | None, float]], image_size: tuple[int, int] = (640, 480),
                 center_px: tuple[float, float] | None = None, prof_px: float = 110.0,
                 handedness: str = "Right") -> None:
        if not sequence:
            raise ValueError("a gesture act needs at least one pose")
        for label, seconds in sequence:
            if label is not None and label not in POSES:
                raise ValueError(f"no demo pose for '{label}' (poses: {', '.join(POSES)})")
            if not seconds > 0:
                raise ValueError(f"each pose is held for more than 0 s, not {seconds}")
        self.sequence = list(sequence)
        self.image_size = image_size
        w, h = image_size
        self.center_px = center_px if center_px is not None else (0.5 * w, 0.5 * h)
        self.prof_px = float(prof_px)
        self.handedness = handedness
        self._ends = np.cumsum([s for _, s in self.sequence])
        self.duration_s = float(self._ends[-1])
        self._skeletons = {label: gesture_skeleton_m(label) for label, _ in self.sequence if label is not None}

    def label_at(self, t_s: float) -> str | None:
        index = min(int(np.searchsorted(self._ends, t_s, side="right")), len(self.sequence) - 1)
        return self.sequence[index][0]

    def image_state_at(self, t_s: float) -> DemoHandState:
        label = self.label_at(t_s)
        return DemoHandState(np.array(self.center_px, dtype=float), self.prof_px, 0.0,
                             1.0 if label not in (None, "fist", "thumbs_up", "thumbs_down") else 0.0, label is not None)

    def observation_at(self, t_s: float, capture_time_s: float, frame_index: int = -1) -> HandObservation | None:
        label = self.label_at(t_s)
        if label is None:
            return None
        world_m = self._skeletons[label]
        prof_m = float(np.linalg.norm(world_m[Landmark.MIDDLE_MCP] - world_m[Landmark.WRIST]))
        image_px = world_m * (self.prof_px / prof_m)
        image_px[:, :2] += np.asarray(self.center_px, dtype=float)
        return HandObservation(image_px, world_m.copy(), self.handedness, 1.0, capture_time_s, self.image_size,
                               frame_index)

    def render(self, observation: HandObservation | None) -> Any:
        return render_demo_frame(observation, self.image_size)


def show_gesture_act(label: str, image_size: tuple[int, int] = (640, 480), lead_s: float = LEAD_S,
                     show_s: float = SHOW_S) -> GestureAct:
    """A fist, the gesture held, then the fist until told otherwise."""
    return GestureAct([(REST_POSE, lead_s), (label, show_s), (REST_POSE, FOREVER_S)], image_size)


def rest_act(image_size: tuple[int, int] = (640, 480)) -> GestureAct:
    """The demo hand at rest: a fist (no program gesture, and it lets go of the arm)."""
    return GestureAct([(REST_POSE, FOREVER_S)], image_size)


def parse_gesture_list(text: str) -> list[str]:
    """``thumbs_up,victory`` → the names; ValueError for one the demo hand cannot make."""
    from handteach.hand.gestures import COUNT_ALIASES

    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError("no gestures given (e.g. thumbs_up,victory)")
    poses = {**{alias: name for name, alias in COUNT_ALIASES.items()}}
    for name in names:
        if name not in POSES and name not in poses:
            raise ValueError(f"the demo hand has no gesture '{name}' (it makes: {', '.join(sorted(POSES))})")
    return names


class DemoGestureDirector:
    """Makes a demo source's hand show the gestures of a list, one each time :meth:`show_next` is
    called (a program starting to wait); after the last one the hand rests."""

    def __init__(self, source: Any, gestures: Sequence[str]) -> None:
        from handteach.hand.gestures import COUNT_ALIASES

        by_alias = {alias: name for name, alias in COUNT_ALIASES.items()}
        self.source = source
        self.gestures = [by_alias.get(g, g) for g in gestures]   # fingers_2 is the victory pose
        self.shown: list[str] = []
        self._lock = threading.Lock()
        source.set_act(lambda size: rest_act(size))

    def show_next(self) -> str | None:
        """The next gesture, shown from the next frame on (None: the list is used up; the hand rests)."""
        with self._lock:
            if len(self.shown) >= len(self.gestures):
                return None
            label = self.gestures[len(self.shown)]
            self.shown.append(label)
        self.source.set_act(lambda size: show_gesture_act(label, size))
        return label


class GestureFeed:
    """Reads a landmark source (the demo hand, a headset) on a thread of its own, classifies each
    hand and passes the held-gesture events to ``on_event`` (a program runner's post_gesture).
    A source without landmarks (a camera) goes through the MediaPipe tracker."""

    def __init__(self, source: Any, on_event: Callable[[GestureEvent], None], hold_s: float = DEFAULT_HOLD_S,
                 gap_s: float = DEFAULT_GAP_S) -> None:
        self.source = source
        self.on_event = on_event
        self.tracker = GestureTracker(hold_s, gap_s)
        self.classifier = GestureClassifier()
        self.frames = 0
        self.fired: list[GestureEvent] = []
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._tracker_thread: Any = None

    def feed(self, observation: HandObservation | None, capture_time_s: float) -> list[GestureEvent]:
        """One frame (observation None: no hand); the events it completes, passed on."""
        self.frames += 1
        events = self.tracker.update(capture_time_s, self.classifier.classify(observation))
        for event in events:
            self.fired.append(event)
            self.on_event(event)
        return events

    def start(self) -> None:
        if getattr(self.source, "provides_landmarks", False):
            self._thread = threading.Thread(target=self._read, name="gesture-feed", daemon=True)
            self._thread.start()
            return
        from handteach.tracking.mediapipe_tracker import TrackerThread

        def on_result(result: Any) -> None:
            self.feed(result.observation, result.frame.capture_time_s)

        self._tracker_thread = TrackerThread(self.source, on_result=on_result)
        self._tracker_thread.start()

    def _read(self) -> None:
        try:
            while not self._stop.is_set():
                frame = self.source.read()
                if frame is None:
                    return
                self.feed(frame.observation, frame.capture_time_s)
        except Exception as exc:     # the feed says why it ended; the program waits on (a lost hand)
            self.error = str(exc)

    def stop(self) -> None:
        self._stop.set()
        if self._tracker_thread is not None:
            self._tracker_thread.stop()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
