"""MediaPipe tracking on the real reference videos, checked against what the frames show.

What the frames show was written down by looking at them (frames exported with OpenCV):

dexretargeting_human_hand.mp4 (621 frames, a right hand, palm to the camera):
- the thumb tip meets the index tip at frame 309/310 (309 blurred, closing) and they stay
  together until frame 333; at 334 the thumb has swung away again;
- the hand closes into a fist at about 251..282 and again from 604 to the end; in a fist
  the curled fingertips lie next to the thumb, so the paper's pixel threshold reads those
  frames as "pinched" too — there the activation pose is absent and no command is sent,
  except for a few frames while the fingers are still coming down;
- elsewhere the thumb is clearly apart from the index (other fingers bend and touch the
  thumb at 360..380, 412..424, 452..476: those are not thumb–index pinches, but the
  thumb–index distance then is about half a palm).
mediapipe_samples_hand.mp4 (202 frames): the open hand hangs small by the body in the
first frames (wrist to fingertips about 45 px of the 640x360 frame), swings up and comes
towards the camera until about frame 60, and is large and near until the end (about
150 px at frame 200).
mediapipe_samples_gesture.mp4 (195 frames): no hand in frames 0..18; a thumb enters at the
bottom edge at frame 19 and the thumbs-up hand rises in front of the face.
"""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest

from handteach.devices.null import NullDevice
from handteach.hand.features import compute_features
from handteach.mapping.seed_b import SeedBMapping
from handteach.robot.profile import load_profile
from handteach.teach.live import LiveController
from handteach.tracking.mediapipe_tracker import (
    STARTUP_FRAMES,
    Mailbox,
    MediaPipeTracker,
    PendingFrame,
    TrackerThread,
)
from handteach.tracking.sources import VideoSource, WebcamSource

SIZE = (640, 360)
PINCH_CLOSES = (308, 311)     # frames where the close may be detected
PINCH_OPENS = (333, 336)      # frames where the open may be detected
FIST_SPANS = ((249, 284), (602, 620))
GESTURE_NO_HAND = range(0, 19)


def _track_video(path, size, max_frames=None):
    with MediaPipeTracker() as tracker, VideoSource(path, paced=False, size=size, max_frames=max_frames) as src:
        return [tracker.track(frame) for frame in src]


@pytest.fixture(scope="module")
def dex(shared_data):
    return _track_video(shared_data / "dexretargeting_human_hand.mp4", SIZE)


@pytest.fixture(scope="module")
def samples_hand(shared_data):
    return _track_video(shared_data / "mediapipe_samples_hand.mp4", None)


@pytest.fixture(scope="module")
def gesture(shared_data):
    return _track_video(shared_data / "mediapipe_samples_gesture.mp4", None, max_frames=60)


@pytest.fixture(scope="module")
def profile():
    return load_profile("px100")


class RecordingDevice(NullDevice):
    def __init__(self, profile) -> None:
        super().__init__(profile)
        self.commands: list[tuple[int, str]] = []
        self.frame = -1

    def move_to(self, q_rad, moving_time_s=2.0, blocking=True):
        self.commands.append((self.frame, "move"))
        return super().move_to(q_rad, moving_time_s, blocking)

    def set_gripper(self, width_m, blocking=False):
        closed = width_m <= self.profile.gripper.closed_width_m + 1e-9
        self.commands.append((self.frame, "close" if closed else "open"))
        return super().set_gripper(width_m, blocking)


def _drive(observations, profile, fps):
    """Run the live control step over tracked frames (camera-like timestamps)."""
    device = RecordingDevice(profile)
    device.connect()
    t = {"now": 0.0}
    controller = LiveController(device, SeedBMapping(profile=profile), clock=lambda: t["now"])
    for i, obs in enumerate(observations):
        t["now"] = i / fps
        device.frame = i
        if obs is not None:
            obs = dataclasses.replace(obs, capture_time_s=i / fps, frame_index=i)
        controller.step(obs)
    return device, controller


def _in(frame, spans):
    return any(a <= frame <= b for a, b in spans)


def test_hand_found_in_almost_every_frame_of_the_dex_video(dex):
    assert len(dex) == 621
    found = [o for o in dex if o is not None]
    assert len(found) >= 615
    for o in found[::50]:
        assert o.is_valid() and o.image_size == SIZE
        assert np.all(np.abs(o.world_m) < 0.25)                  # metres, around the hand
        assert 0.5 <= o.score <= 1.0


def test_pinch_closes_and_opens_where_thumb_and_index_touch_and_part(dex, profile):
    device, _ = _drive(dex, profile, fps=30.0)
    gripper = [(f, c) for f, c in device.commands if c != "move"]
    assert gripper[0][1] == "open"                               # the first command opens
    closes = [f for f, c in gripper if c == "close" and not _in(f, FIST_SPANS)]
    opens = [f for f, c in gripper if c == "open" and not _in(f, FIST_SPANS)]
    assert len(closes) == 1 and PINCH_CLOSES[0] <= closes[0] <= PINCH_CLOSES[1]
    assert any(PINCH_OPENS[0] <= f <= PINCH_OPENS[1] for f in opens)
    # closed through the whole contact, and a command went out on every one of those frames
    moves = {f for f, c in device.commands if c == "move"}
    assert set(range(PINCH_CLOSES[1] + 1, PINCH_OPENS[0])) <= moves
    raw = SeedBMapping()
    for i in range(PINCH_CLOSES[1] + 1, PINCH_OPENS[0]):
        assert compute_features(dex[i]).pinch_px < raw.config_for(SIZE).pinch_threshold_px


def test_no_detection_and_no_command_before_the_hand_appears(gesture, profile):
    assert all(gesture[i] is None for i in GESTURE_NO_HAND)
    assert sum(o is not None for o in gesture[19:60]) > 20       # and the hand is found once it is there
    device, controller = _drive(gesture[:19], profile, fps=25.0)
    assert device.commands == [] and controller.stats.commands == 0


def test_hand_coming_towards_the_camera_raises_prof_and_the_shoulder(samples_hand):
    assert sum(o is not None for o in samples_hand) >= 195
    prof = np.array([compute_features(o).prof_px if o is not None else np.nan for o in samples_hand])
    early, late = np.nanmedian(prof[:15]), np.nanmedian(prof[150:])
    # the hand's apparent size grows about threefold (45 px → 150 px seen in the frames)
    assert late > 2.0 * early
    mapping = SeedBMapping()
    shoulder = np.array([mapping.joints_for_features(compute_features(o))[1]
                         for o in samples_hand if o is not None])
    assert np.median(shoulder[-50:]) > np.median(shoulder[:15]) + 0.5    # the arm leans forward
    # and it grows over the clip, not only at its ends
    thirds = [np.nanmedian(prof[a:b]) for a, b in ((0, 30), (30, 70), (100, 202))]
    assert thirds[0] < thirds[1] < thirds[2]


def test_still_image_hand_is_found(shared_data):
    import cv2

    image = cv2.imread(str(shared_data / "mediapipe_samples_hand.jpg"))
    with MediaPipeTracker() as tracker:
        obs = tracker.track_image(image, 0.0)
    assert obs is not None and obs.is_valid() and obs.image_size == (640, 427)


def test_the_tracker_gives_what_mediapipe_hands_process_gives(shared_data):
    """The tracker drives MediaPipe's graph itself (in two halves, see _HandsRun): on the real
    clip its landmarks, world landmarks and handedness are those of Hands.process(), frame for
    frame; a Hands without the graph's attributes goes through process() and agrees too."""
    import cv2
    from mediapipe.python.solutions import hands as mp_hands

    class ProcessOnly:   # what a MediaPipe whose internals differ offers: process() alone
        def __init__(self) -> None:
            self._inner = mp_hands.Hands(static_image_mode=False, max_num_hands=1, model_complexity=1)

        def process(self, rgb):
            return self._inner.process(rgb)

        def close(self) -> None:
            self._inner.close()

    reference = mp_hands.Hands(static_image_mode=False, max_num_hands=1, model_complexity=1)
    ours, fallback = MediaPipeTracker(), MediaPipeTracker()
    fallback._hands = ProcessOnly()
    seen = 0
    try:
        with VideoSource(shared_data / "dexretargeting_human_hand.mp4", paced=False, size=SIZE,
                         max_frames=60, start_frame=280) as src:
            for frame in src:
                result = reference.process(cv2.cvtColor(frame.image, cv2.COLOR_BGR2RGB))
                for tracker in (ours, fallback):
                    obs = tracker.track(frame)
                    assert (obs is None) == (not result.multi_hand_landmarks)
                    if obs is None:
                        continue
                    lm = result.multi_hand_landmarks[0].landmark
                    expected_px = np.array([[p.x * SIZE[0], p.y * SIZE[1], p.z * SIZE[0]] for p in lm])
                    world = result.multi_hand_world_landmarks[0].landmark
                    np.testing.assert_allclose(obs.image_px, expected_px, atol=1e-9)
                    np.testing.assert_allclose(obs.world_m, [[p.x, p.y, p.z] for p in world], atol=1e-9)
                    assert obs.handedness == result.multi_handedness[0].classification[0].label
                    assert obs.frame_index == frame.index
                    seen += 1
    finally:
        reference.close()
        ours.close()
        fallback.close()
    assert seen >= 100     # a hand in most of the 60 frames, for both


# -- the tracker thread -------------------------------------------------------------------
class SlowTracker:
    """Stands in for MediaPipe: 40 ms a frame, so a fast source must drop frames."""

    def __init__(self) -> None:
        self.seen: list[int] = []
        self.closed = False

    def load(self) -> None:
        pass

    def track(self, frame):
        time.sleep(0.04)
        self.seen.append(frame.index)
        return None

    # the thread's interface: hand a frame over, then wait for its answer
    def submit(self, frame):
        return PendingFrame(frame, None)

    def collect(self, pending):
        return self.track(pending.frame)

    def close(self) -> None:
        self.closed = True


class ClipThatWaitsForTheStartUp(VideoSource):
    """The clip as fast as it decodes, except that from its middle on, while the tracker is still
    on its start-up frames, it reads a frame only once the tracker has finished the one before:
    however slowly a loaded machine runs the tracker, its start-up ends with frames still to come."""

    HOLD_FROM_FRAME = 101

    def __init__(self, path, start_up_done, last_finished) -> None:
        super().__init__(path, paced=False, size=(320, 180))
        self._start_up_done, self._last_finished = start_up_done, last_finished
        self.frames_read = 0
        self.waiting = False

    def read(self):
        while self._count >= self.HOLD_FROM_FRAME and not self._start_up_done() \
                and self._last_finished() != self._count - 1:
            self.waiting = True
            time.sleep(0.001)
        self.waiting = False
        frame = super().read()
        self.frames_read = self._count
        return frame


class TrackerBehindTheClip(SlowTracker):
    """A tracker slower than its source by construction, not by the machine's speed: it finishes a
    frame only once the clip has read two more (or ended, or waits for it), so the frame after
    it is always replaced."""

    def __init__(self) -> None:
        super().__init__()
        self.clip: ClipThatWaitsForTheStartUp | None = None

    def track(self, frame):
        clip = self.clip
        assert clip is not None
        while clip.frames_read < frame.index + 3 and clip.is_open and not clip.waiting:
            time.sleep(0.001)
        return super().track(frame)


def test_thread_tracks_the_newest_frame_and_counts_the_dropped(shared_data):
    tracker = TrackerBehindTheClip()
    holder = {}
    source = ClipThatWaitsForTheStartUp(
        shared_data / "mediapipe_samples_hand.mp4",
        start_up_done=lambda: holder["thread"].stats.tracked >= STARTUP_FRAMES,
        last_finished=lambda: tracker.seen[-1] if tracker.seen else -1)
    tracker.clip = source
    thread = holder["thread"] = TrackerThread(source, tracker)   # type: ignore[arg-type]
    thread.start()
    assert thread.wait(30.0)
    thread.stop()
    s, seen = thread.stats, tracker.seen
    assert s.captured == 202 and thread.error is None
    assert seen == sorted(set(seen)) and seen[-1] == 201          # newer frames only; the last one is tracked
    assert len(seen) == s.tracked > STARTUP_FRAMES
    untracked = set(range(s.captured)) - set(seen)
    assert s.tracked + s.dropped + s.dropped_at_start == s.captured   # one slot: nothing else is held
    # A frame replaced before the tracker took its last start-up frame was dropped during the
    # start-up, one replaced after it took the first frame beyond was dropped in the steady state;
    # in between it depends on when the replacement came.
    last_start_up, first_steady = seen[STARTUP_FRAMES - 1], seen[STARTUP_FRAMES]
    assert len({i for i in untracked if i < last_start_up}) <= s.dropped_at_start
    assert s.dropped_at_start <= len({i for i in untracked if i < first_steady})
    assert s.dropped >= 1 and s.dropped_at_start >= 1
    assert not thread.running and not source.is_open and tracker.closed


def test_thread_stops_cleanly_and_releases_the_video(shared_data):
    results = []
    source = VideoSource(shared_data / "mediapipe_samples_hand.mp4", paced=True)
    thread = TrackerThread(source, on_result=results.append)
    thread.start()
    deadline = time.monotonic() + 20.0
    while len(results) < 5 and time.monotonic() < deadline:
        time.sleep(0.02)
    thread.stop(timeout_s=5.0)
    assert len(results) >= 5 and any(r.observation is not None for r in results)
    assert not thread.running and not source.is_open
    assert thread.tracker._hands is None                           # the model is released too
    assert all(r.observation is None or r.observation.capture_time_s == r.frame.capture_time_s for r in results)
    assert not [t for t in threading.enumerate() if t.name.startswith("handteach-")]


def test_thread_reports_a_missing_camera_and_ends():
    thread = TrackerThread(WebcamSource(57), SlowTracker())     # type: ignore[arg-type]
    thread.start()
    assert thread.wait(10.0)
    thread.stop()
    assert thread.error is not None and "camera 57" in thread.error
    assert not thread.running


def test_mailbox_keeps_only_the_newest():
    box: Mailbox[int] = Mailbox()
    assert box.put(1) is False
    assert box.put(2) is True                                      # 1 was dropped
    assert box.take(0.01) == 2
    assert box.take(0.01) is None
    box.put(3)
    box.close()
    assert box.take(0.01) == 3 and box.take(0.01) is None


def test_thread_can_be_stopped_from_its_own_callback(shared_data):
    holder = {}

    def on_result(result):
        if result.frame.index >= 3:
            holder["thread"].stop()

    source = VideoSource(shared_data / "mediapipe_samples_hand.mp4", paced=False, size=(320, 180))
    thread = TrackerThread(source, SlowTracker(), on_result=on_result)   # type: ignore[arg-type]
    holder["thread"] = thread
    thread.start()
    assert thread.wait(10.0)
    thread.stop()
    assert thread.error is None and not thread.running and not source.is_open
    assert thread.stats.tracked < 10


def test_results_reach_the_callback_in_order_on_their_own_thread_while_the_next_frame_is_tracked(shared_data):
    """The control step runs beside the tracker, not after it: the tracker is on the next frame
    while the callback still handles the last one, and a lossless run delivers every result in order."""
    tracked_at: list[tuple[int, float]] = []

    class StampingTracker(SlowTracker):
        def track(self, frame):
            tracked_at.append((frame.index, time.monotonic()))
            return super().track(frame)

    handled: list[tuple[int, str, float, float]] = []

    def slow_callback(result):
        start = time.monotonic()
        time.sleep(0.03)                                        # a control step that takes its time
        handled.append((result.frame.index, threading.current_thread().name, start, time.monotonic()))

    source = VideoSource(shared_data / "mediapipe_samples_hand.mp4", paced=False, size=(320, 180), max_frames=25)
    thread = TrackerThread(source, StampingTracker(), on_result=slow_callback, lossless=True)  # type: ignore[arg-type]
    thread.start()
    assert thread.wait(20.0)
    thread.stop()
    assert thread.error is None
    assert [index for index, *_ in handled] == list(range(25))   # every result, in order, once finished
    assert {name for _, name, *_ in handled} == {"handteach-results"}
    starts = dict(tracked_at)
    overlapped = sum(1 for index, _, _, end in handled if index + 1 in starts and starts[index + 1] < end)
    assert overlapped >= 20, f"the tracker waited for the callback on {25 - overlapped} frames"
    assert thread.stats.results_dropped == 0


def test_a_waiting_frame_goes_to_the_tracker_before_the_last_result_goes_to_the_callback(shared_data):
    """The control step's Python must not hold the interpreter while the tracker hands the next
    frame over: with a frame already waiting, the callback of frame N starts only once frame N+1
    has been submitted (a hand-over made slow here, so that the other order would show)."""
    submitted_at: dict[int, float] = {}

    class SlowHandOver(SlowTracker):
        def submit(self, frame):
            time.sleep(0.005)
            submitted_at[frame.index] = time.monotonic()
            return PendingFrame(frame, None)

        def collect(self, pending):
            time.sleep(0.01)
            return None

    started_at: dict[int, float] = {}
    source = VideoSource(shared_data / "mediapipe_samples_hand.mp4", paced=False, size=(320, 180), max_frames=30)
    def on_result(result):
        started_at.setdefault(result.frame.index, time.monotonic())

    thread = TrackerThread(source, SlowHandOver(), on_result=on_result, lossless=True)  # type: ignore[arg-type]
    thread.start()
    assert thread.wait(20.0)
    thread.stop()
    assert thread.error is None and sorted(started_at) == list(range(30))
    # lossless at full speed: the next frame is decoded (a few ms) long before a frame is tracked
    late = [i for i in range(29) if started_at[i] < submitted_at[i + 1]]
    assert len(late) <= 2, f"callbacks started before the next frame was handed over: {late}"
