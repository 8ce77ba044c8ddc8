"""MediaPipe Hands (0.10.21, ``mp.solutions.hands``) as a tracker, and the thread that runs it.

:class:`MediaPipeTracker` turns one frame into a :class:`HandObservation` (synchronous: for
tests and benchmarks). :class:`TrackerThread` runs a source and the tracker on two worker
threads joined by a one-slot mailbox: the tracker always works on the newest frame and a
frame it had no time for is dropped and counted, so a slow machine lags by at most one frame
instead of building up a queue.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from handteach.hand.landmarks import NUM_LANDMARKS, HandObservation
from handteach.thread_priority import CAPTURE_NICE, hand_over_the_interpreter_quickly, lower_this_threads_priority
from handteach.tracking.sources import Frame, FrameSource, SourceError

T = TypeVar("T")
MAX_QUEUED_RESULTS = 8   # live: results waiting for a slow callback beyond this lose the oldest
STARTUP_FRAMES = 3     # drops before the tracker has finished this many frames count as start-up


@dataclass(frozen=True)
class TrackerConfig:
    model_complexity: int = 1            # the full landmark model: better fingertips than 0
    max_num_hands: int = 1               # one operator hand drives the arm
    min_detection_confidence: float = 0.5
    min_tracking_confidence: float = 0.5
    # video mode: the palm detector runs only when tracking is lost, which is what keeps a
    # frame near 10 ms; still images set this to True
    static_image_mode: bool = False


class _HandsRun:
    """One frame through MediaPipe Hands' graph, in two halves: start (in the constructor) and
    :meth:`finish`.

    ``Hands.process()`` does both at once, and builds a new result type on every call (a
    quarter of a millisecond of Python a frame). This feeds the solution's own graph and
    reads its outputs the way ``process()`` does (MediaPipe 0.10.21's ``SolutionBase``); a
    MediaPipe without those attributes gets ``process()`` itself, whole, in :meth:`finish`.
    """

    OUTPUTS = ("multi_hand_landmarks", "multi_hand_world_landmarks", "multi_handedness")

    GRAPH_ATTRIBUTES = ("_graph", "_graph_outputs", "_simulated_timestamp")

    @classmethod
    def can_drive_graph(cls, hands: Any) -> bool:
        """Whether this Hands has the graph attributes (asked once, when the model loads)."""
        return all(hasattr(hands, name) for name in cls.GRAPH_ATTRIBUTES)

    def __init__(self, hands: Any, rgb: np.ndarray, drive_graph: bool) -> None:
        self._hands, self._rgb = hands, rgb
        self._started = drive_graph
        if self._started:
            from mediapipe.python import packet_creator
            from mediapipe.python._framework_bindings import image_frame

            hands._graph_outputs.clear()
            hands._simulated_timestamp += 33333     # as process(): 30 fps of simulated time
            packet = packet_creator.create_image_frame(rgb, image_format=image_frame.ImageFormat.SRGB)
            hands._graph.add_packet_to_input_stream(stream="image", packet=packet.at(hands._simulated_timestamp))

    def finish(self) -> tuple[list[Any], list[Any], list[Any]]:
        """(hand landmarks, world landmarks, handedness), one entry per hand."""
        if not self._started:
            result = self._hands.process(self._rgb)
            return tuple(list(getattr(result, name) or []) for name in self.OUTPUTS)  # type: ignore[return-value]
        from mediapipe.python import packet_getter

        self._hands._graph.wait_until_idle()
        outputs = self._hands._graph_outputs

        def protos(name: str) -> list[Any]:
            packet = outputs.get(name)
            return [] if packet is None or packet.is_empty() else list(packet_getter.get_proto_list(packet))

        return protos(self.OUTPUTS[0]), protos(self.OUTPUTS[1]), protos(self.OUTPUTS[2])


@dataclass(frozen=True)
class PendingFrame:
    """A frame handed to the tracker (:meth:`MediaPipeTracker.submit`) and not yet collected."""

    frame: Frame
    run: _HandsRun | None          # None: the frame carries its own answer


class MediaPipeTracker:
    """MediaPipe Hands; the model loads on first use. Thread-safe (one frame at a time)."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._hands: Any = None
        self._drives_graph: tuple[Any, bool] | None = None   # (the Hands asked, its answer)
        self._lock = threading.Lock()

    def _ensure_model(self) -> Any:
        if self._hands is None:
            from mediapipe.python.solutions import hands as mp_hands

            c = self.config
            self._hands = mp_hands.Hands(
                static_image_mode=c.static_image_mode, max_num_hands=c.max_num_hands,
                model_complexity=c.model_complexity, min_detection_confidence=c.min_detection_confidence,
                min_tracking_confidence=c.min_tracking_confidence,
            )
        return self._hands

    def load(self, warm_up_size: tuple[int, int] | None = (640, 480)) -> None:
        """Load the model now (it takes up to a few seconds), not on the first frame.

        Then two blank frames go through it: the graph's first run costs a quarter of a second
        more than the others, which a paced source would pay in dropped frames. (The
        landmark model's own first run, tens of ms, comes with the first hand.)"""
        with self._lock:
            hands = self._ensure_model()
            if warm_up_size is not None:
                blank = np.zeros((warm_up_size[1], warm_up_size[0], 3), dtype=np.uint8)
                blank.flags.writeable = False
                for _ in range(2):
                    hands.process(blank)
                hands.reset()    # the blank frames must leave no tracking state behind

    def track(self, frame: Frame) -> HandObservation | None:
        """The hand in this frame, or None. Frames carrying landmarks are passed through."""
        return self.collect(self.submit(frame))

    def track_image(
        self, image_bgr: np.ndarray, capture_time_s: float, frame_index: int = -1
    ) -> HandObservation | None:
        return self.track(Frame(image_bgr, capture_time_s, frame_index))

    def submit(self, frame: Frame) -> PendingFrame:
        """Hand a frame to MediaPipe, which tracks it on its own threads; :meth:`collect` waits
        for the answer. Every submit must be collected (one frame at a time: the tracker stays
        locked in between), so a thread can start the next frame before it does other work."""
        if frame.observation is not None or frame.tracked:
            return PendingFrame(frame, None)
        import cv2

        rgb = cv2.cvtColor(frame.image, cv2.COLOR_BGR2RGB)
        rgb.flags.writeable = False
        self._lock.acquire()
        try:
            hands = self._ensure_model()
            if self._drives_graph is None or self._drives_graph[0] is not hands:
                self._drives_graph = (hands, _HandsRun.can_drive_graph(hands))
            run = _HandsRun(hands, rgb, self._drives_graph[1])
        except BaseException:
            self._lock.release()
            raise
        return PendingFrame(frame, run)

    def collect(self, pending: PendingFrame) -> HandObservation | None:
        """The hand in a submitted frame, or None (waits while MediaPipe works on it)."""
        frame, run = pending.frame, pending.run
        if run is None:
            return frame.observation
        try:
            landmarks_list, world_list, handedness_list = run.finish()
        finally:
            self._lock.release()
        if not landmarks_list:
            return None
        h, w = frame.image.shape[:2]
        landmarks = landmarks_list[0].landmark
        image_px = np.array([[p.x * w, p.y * h, p.z * w] for p in landmarks], dtype=float)
        if world_list:
            world_m = np.array([[p.x, p.y, p.z] for p in world_list[0].landmark], dtype=float)
        else:
            world_m = np.full((NUM_LANDMARKS, 3), np.nan)
        handedness, score = "Unknown", 0.0
        if handedness_list:
            category = handedness_list[0].classification[0]
            # MediaPipe assumes a mirrored (selfie) image: on a camera that is not mirrored a
            # right hand reads "Left". Reported as MediaPipe gives it.
            handedness, score = str(category.label), float(category.score)
        # when the landmarks were ready: the first stage of the per-stage latency
        return HandObservation(image_px, world_m, handedness, score, frame.capture_time_s, (w, h), frame.index,
                               {"landmarks_time_s": time.monotonic()})

    def close(self) -> None:
        with self._lock:
            if self._hands is not None:
                self._hands.close()
                self._hands = None

    def __enter__(self) -> MediaPipeTracker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Mailbox(Generic[T]):
    """One slot. put() replaces what is there (and says so); take() waits for an item."""

    def __init__(self) -> None:
        self._item: T | None = None
        self._has_item = False
        self._closed = False
        self._cond = threading.Condition()

    def put(self, item: T) -> bool:
        """Store item; True if it replaced one nobody had taken (a dropped frame)."""
        with self._cond:
            replaced = self._has_item
            self._item, self._has_item = item, True
            self._cond.notify_all()
            return replaced

    def put_when_empty(self, item: T, timeout_s: float | None = None) -> bool:
        """Wait until the slot is free (lossless mode); False if closed or timed out."""
        with self._cond:
            if not self._cond.wait_for(lambda: not self._has_item or self._closed, timeout_s):
                return False
            if self._closed:
                return False
            self._item, self._has_item = item, True
            self._cond.notify_all()
            return True

    def take(self, timeout_s: float | None = None) -> T | None:
        with self._cond:
            if not self._cond.wait_for(lambda: self._has_item or self._closed, timeout_s):
                return None
            if not self._has_item:
                return None
            item, self._item, self._has_item = self._item, None, False
            self._cond.notify_all()
            return item

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed


@dataclass(frozen=True)
class TrackResult:
    frame: Frame
    observation: HandObservation | None
    tracked_time_s: float                # time.monotonic() when tracking finished


@dataclass
class TrackerStats:
    captured: int = 0
    tracked: int = 0
    detected: int = 0
    dropped: int = 0                     # frames replaced in the mailbox before tracking, steady state
    # frames replaced while the tracker ran its first frames (each model's first run is slow):
    # a start-up cost, counted apart from the drops of a tracker too slow for its source
    dropped_at_start: int = 0
    results_dropped: int = 0             # live only: results a slow callback never got (see TrackerThread)


class TrackerThread:
    """Source → newest-frame mailbox → tracker → results, on three threads.

    ``on_result`` runs on a results thread of its own, in order, so the tracker starts on the
    next frame at once instead of waiting for the control step or the frame's scaling (on 2
    cores that wait cost a tenth of the tracker's throughput). A next frame that is already
    waiting is handed to MediaPipe before the result is passed on: the callback's Python then
    runs while MediaPipe computes, not while this thread needs the interpreter. With
    ``lossless=True`` the source waits for the tracker instead of dropping frames, and every
    result is delivered (benchmarks of throughput, offline processing of a file); live, a
    results queue longer than ``MAX_QUEUED_RESULTS`` loses its oldest (counted in
    ``stats.results_dropped``).
    """

    def __init__(self, source: FrameSource, tracker: MediaPipeTracker | None = None,
                 on_result: Callable[[TrackResult], None] | None = None, lossless: bool = False,
                 close_tracker: bool = True, tracker_nicer_by: int = 0) -> None:
        self.source = source
        self.tracker = tracker or MediaPipeTracker()
        self.on_result = on_result
        self.lossless = lossless
        self.tracker_nicer_by = tracker_nicer_by   # the window's tracker yields to the GUI thread
        self.close_tracker = close_tracker or tracker is None
        self.stats = TrackerStats()
        self.error: str | None = None
        self.finished = threading.Event()       # the source ended (or failed) and all is tracked
        self._mailbox: Mailbox[Frame] = Mailbox()
        self._stop = threading.Event()
        self._ready = threading.Event()          # the model is loaded: frames may start
        self._latest: TrackResult | None = None
        self._lock = threading.Lock()
        self._capture_thread: threading.Thread | None = None
        self._track_thread: threading.Thread | None = None
        self._result_thread: threading.Thread | None = None
        self._results: deque[TrackResult] = deque()
        self._results_cond = threading.Condition()
        self._tracking_done = False

    def start(self) -> None:
        if self._capture_thread is not None:
            raise RuntimeError("tracker thread already started")
        hand_over_the_interpreter_quickly()   # MediaPipe's results reach Python on its own threads
        self._capture_thread = threading.Thread(target=self._capture_loop, name="handteach-capture", daemon=True)
        self._track_thread = threading.Thread(target=self._track_loop, name="handteach-tracker", daemon=True)
        if self.on_result is not None:
            self._result_thread = threading.Thread(target=self._result_loop, name="handteach-results", daemon=True)
            self._result_thread.start()
        self._track_thread.start()
        self._capture_thread.start()

    def latest(self) -> TrackResult | None:
        with self._lock:
            return self._latest

    @property
    def running(self) -> bool:
        return any(t is not None and t.is_alive()
                   for t in (self._capture_thread, self._track_thread, self._result_thread))

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for the end of a finite source; True if it ended."""
        return self.finished.wait(timeout_s)

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop both threads, release the source (and the tracker if it owns it)."""
        self._stop.set()
        self._mailbox.close()
        with self._results_cond:
            self._results_cond.notify_all()
        self.source.interrupt()     # a source waiting for the network returns now
        for thread in (self._capture_thread, self._track_thread, self._result_thread):
            # stop() may come from on_result, i.e. from the results thread itself
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout_s)
        if self._capture_thread is None:   # never started: still release what we hold
            self.source.close()
        if self.close_tracker:
            self.tracker.close()

    def __enter__(self) -> TrackerThread:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- threads ------------------------------------------------------------------------
    def _capture_loop(self) -> None:
        # before the source opens: a video's decoder threads start from this thread and inherit it
        lower_this_threads_priority(CAPTURE_NICE)
        try:
            # no frames while the model loads: they would all be dropped or wait for seconds
            while not self._ready.wait(0.05):
                if self._stop.is_set():
                    return
            if not self.source.is_open:
                self.source.open()
            while not self._stop.is_set():
                frame = self.source.read()
                if frame is None:
                    break
                self.stats.captured += 1
                if self.lossless:
                    while not self._stop.is_set() and not self._mailbox.put_when_empty(frame, 0.1):
                        if self._mailbox.closed:
                            break
                else:
                    # the phase is read before the put: read after it, this thread could be
                    # preempted in between while the tracker ends its start-up, and a frame
                    # replaced during the start-up would count as a steady drop
                    starting = self.stats.tracked < STARTUP_FRAMES
                    if self._mailbox.put(frame):
                        if starting:
                            self.stats.dropped_at_start += 1
                        else:
                            self.stats.dropped += 1
        except SourceError as exc:
            self.error = str(exc)
        except Exception as exc:  # a broken source must report, not vanish
            self.error = f"{self.source.name}: {exc}"
        finally:
            self.source.close()
            self._mailbox.close()

    def _track_loop(self) -> None:
        if self.tracker_nicer_by:
            # before the model loads: MediaPipe's own threads start from this one and inherit it
            lower_this_threads_priority(self.tracker_nicer_by)
        pending: PendingFrame | None = None
        try:
            if not self.source.provides_landmarks:
                self.tracker.load()
            self._ready.set()
            frame = self._wait_for_frame()
            if frame is not None:
                pending = self.tracker.submit(frame)
            while pending is not None:
                current, pending = pending, None
                observation = self.tracker.collect(current)
                result = TrackResult(current.frame, observation, time.monotonic())
                self.stats.tracked += 1
                if observation is not None:
                    self.stats.detected += 1
                with self._lock:
                    self._latest = result
                # A frame that is already waiting goes to MediaPipe before this result goes to
                # the control step: started first, the step's Python holds the interpreter
                # while this thread hands the frame over (that took 1.8 ms more a frame).
                waiting = None if self._stop.is_set() else self._mailbox.take(0.0)
                if waiting is not None:
                    pending = self.tracker.submit(waiting)
                if self.on_result is not None:
                    self._queue_result(result)
                if pending is None:
                    frame = self._wait_for_frame()
                    if frame is not None:
                        pending = self.tracker.submit(frame)
        except Exception as exc:
            self.error = f"tracker: {exc}"
            self._stop.set()
            self._mailbox.close()
            if pending is not None:   # the tracker stays locked until its frame is collected
                try:
                    self.tracker.collect(pending)
                except Exception:
                    pass
        finally:
            self._ready.set()
            with self._results_cond:
                self._tracking_done = True
                self._results_cond.notify_all()
            if self.on_result is None:
                self.finished.set()

    def _wait_for_frame(self) -> Frame | None:
        """The next frame; None once the source has ended or the thread stops."""
        while not self._stop.is_set():
            frame = self._mailbox.take(0.1)
            if frame is not None:
                return frame
            if self._mailbox.closed:
                return None
        return None

    def _queue_result(self, result: TrackResult) -> None:
        with self._results_cond:
            if not self.lossless and len(self._results) >= MAX_QUEUED_RESULTS:
                self._results.popleft()       # live: the newest results matter, not a backlog
                self.stats.results_dropped += 1
            self._results.append(result)
            self._results_cond.notify_all()

    def _result_loop(self) -> None:
        assert self.on_result is not None
        try:
            while True:
                with self._results_cond:
                    self._results_cond.wait_for(lambda: bool(self._results) or self._tracking_done
                                                or self._stop.is_set())
                    if not self._results or self._stop.is_set():
                        if self._tracking_done or self._stop.is_set():
                            break
                        continue
                    result = self._results.popleft()
                self.on_result(result)
        except Exception as exc:   # a failing callback ends the tracking, as it says
            self.error = f"tracker: {exc}"
            self._stop.set()
            self._mailbox.close()
        finally:
            self.finished.set()
