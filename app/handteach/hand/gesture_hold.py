"""Held gestures: a gesture counts once it is held, and only after the hand showed something else.

:class:`GestureTracker` takes one frame at a time, ``(time_s, result)`` with the frame's capture
time and its :class:`~handteach.hand.gestures.GestureResult` (None: no hand). Every name is
followed on its own, so the pointing hand fires ``pointing`` and ``fingers_1`` together, and a
hand going from pointing to a thumbs up fires ``thumbs_up`` but not ``fingers_1`` again.

The rules, per name:

- **Hold**: the name fires when it has been shown for ``hold_s`` (0.5 s) since its run began,
  on the first frame that shows it at or after that time.
- **Once**: a run fires at most once. Holding a thumbs up for a minute is one event.
- **Change first**: a name fires only if, before its run, the tracker saw a frame without it
  (another gesture, no gesture, or no hand) for longer than the gap tolerance. A tracker that
  starts while the hand already shows the gesture therefore waits until the hand changes: a
  program's ``wait gesture`` must not be answered by the gesture that answered the previous one.
- **Gap tolerance**: frames without the name (a lost hand, a frame read as another gesture)
  for up to ``gap_s`` (0.25 s) do not end a run: the hold goes on counting through them. Live
  tracking drops the hand for a frame or two now and then (motion blur, a VR headset's
  tracking drops, a frame read wrongly while the fingers move); at 30 fps 0.25 s is seven
  frames, short of a deliberate change of pose, which takes the hand through other poses for
  longer. A gap longer than that ends the run, and counts as "something else" for the next.

Time is the observation's capture time, so a slow tracker or control thread does not stretch
or shrink the hold; a frame older than the last one (a new source, a restarted clock) resets
the tracker.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from handteach.hand.gestures import GESTURE_NAMES, GestureResult

DEFAULT_HOLD_S = 0.5
DEFAULT_GAP_S = 0.25


@dataclass(frozen=True)
class GestureEvent:
    """A gesture held long enough: it fired on the frame captured at ``time_s``."""

    name: str
    time_s: float            # capture time of the frame that completed the hold [s]
    started_s: float         # capture time of the run's first frame [s]
    confidence: float        # the name's confidence in the firing frame
    handedness: str          # of the hand in that frame ("Right" / "Left")


@dataclass
class _Run:
    armed: bool = False              # a frame without the name came before (for longer than the gap)
    started_s: float | None = None   # the current run's first frame; None: no run
    last_seen_s: float = 0.0
    fired: bool = False


class GestureTracker:
    """Held-gesture events from a stream of per-frame gesture results (see the module's rules)."""

    def __init__(self, hold_s: float = DEFAULT_HOLD_S, gap_s: float = DEFAULT_GAP_S,
                 names: Iterable[str] = GESTURE_NAMES) -> None:
        if not hold_s >= 0.0 or not gap_s >= 0.0:
            raise ValueError(f"hold and gap must be 0 s or more, not {hold_s}, {gap_s}")
        self.hold_s = float(hold_s)
        self.gap_s = float(gap_s)
        self.names = tuple(names)
        self._runs = {name: _Run() for name in self.names}
        self._last_time_s: float | None = None

    def reset(self) -> None:
        """Forget everything: the next frames start afresh (nothing armed)."""
        self._runs = {name: _Run() for name in self.names}
        self._last_time_s = None

    def update(self, time_s: float, result: GestureResult | None) -> list[GestureEvent]:
        """Feed one frame (``result`` None: no hand); the events it completes (often none)."""
        t = float(time_s)
        if self._last_time_s is not None and t < self._last_time_s:
            self.reset()
        self._last_time_s = t
        events: list[GestureEvent] = []
        for name, run in self._runs.items():
            shown = result is not None and result.shows(name)
            if run.started_s is not None and t - run.last_seen_s > self.gap_s:
                # the run ended in a gap longer than the tolerance: that was "something else"
                run.started_s, run.fired, run.armed = None, False, True
            if not shown:
                if run.started_s is None:
                    run.armed = True
                continue
            if run.started_s is None:
                run.started_s, run.fired = t, False
            run.last_seen_s = t
            if run.armed and not run.fired and t - run.started_s >= self.hold_s - 1e-9:
                run.fired, run.armed = True, False
                assert result is not None
                events.append(GestureEvent(name, t, run.started_s, float(result.confidences.get(name, 0.0)),
                                           result.handedness))
        return events

    def holding(self, time_s: float | None = None) -> dict[str, float]:
        """name -> seconds held so far, for every name in a run now (at ``time_s``, or the last frame)."""
        t = self._last_time_s if time_s is None else float(time_s)
        if t is None:
            return {}
        return {name: t - run.started_s for name, run in self._runs.items() if run.started_s is not None}
