"""``handteach track SOURCE``: run hand tracking alone and report what it saw and how fast."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import Any


def parse_size(text: str | None) -> tuple[int, int] | None:
    if not text:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 640x360, not '{text}'") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, not '{text}'")
    return w, h


def positive_seconds(text: str) -> float:
    """An argparse type: a time span that must be more than zero."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number of seconds") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be more than 0 seconds, not '{text}'")
    return value


def add_source_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--size", type=parse_size, default=None, metavar="WxH",
                        help="resize frames to this size (e.g. 640x360)")
    parser.add_argument("--fast", action="store_true",
                        help="read a video file as fast as it decodes (every frame) instead of at its own fps")
    parser.add_argument("--duration", type=positive_seconds, default=None, metavar="S",
                        help="stop after this many seconds (a webcam runs until Ctrl-C otherwise)")


def connect_or_release(device: Any, source: Any, command: str) -> bool:
    """Connect the arm; if it fails, close the source (a camera must not stay open behind a
    failed arm) and say why. True when connected."""
    try:
        device.connect()
    except Exception as exc:
        source.close()
        print(f"handteach {command}: cannot connect the arm: {exc}", file=sys.stderr)
        return False
    return True


def run_tracker(thread: Any, duration_s: float | None, on_tick: Callable[[], None] | None = None,
                tick_s: float = 0.1) -> float:
    """Run a started-by-us TrackerThread until it ends, duration_s passes or Ctrl-C; every tick
    calls on_tick (e.g. the live loop's watchdog). Stops the thread; returns the seconds it ran."""
    started = time.monotonic()
    thread.start()
    try:
        while not thread.wait(tick_s):
            if on_tick is not None:
                on_tick()
            if duration_s is not None and time.monotonic() - started >= duration_s:
                break
    except KeyboardInterrupt:
        pass
    finally:
        thread.stop()
    return max(time.monotonic() - started, 1e-9)


def announce_vr(source: Any, command: str) -> None:
    """A VR source: say where the headset's browser must go (stderr: stdout may carry JSON)."""
    url = getattr(source, "url", None)
    if url:
        print(f"handteach {command}: open {url} in the headset's browser", file=sys.stderr, flush=True)


def vr_counts(source: Any) -> dict[str, Any] | None:
    """The VR server's message counts (None for other sources)."""
    server = getattr(source, "server", None)
    if server is None:
        return None
    s = server.stats
    return {"rate_hz": server.streamed_rate_hz(),
            "messages": s.messages, "accepted": s.accepted, "detected": s.detected, "invalid": s.invalid,
            "dropped": s.dropped, "connections": s.connections, "last_refusal": s.last_refusal}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", metavar="SOURCE",
                        help="webcam:N, a video or image path, demo, or vr[:PORT][:lan] (a VR headset)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_source_arguments(parser)


def _percentiles_ms(values_s: list[float]) -> dict[str, float | None]:
    import numpy as np

    if not values_s:
        return {"p50": None, "p99": None}
    ms = np.asarray(values_s) * 1000.0
    return {"p50": round(float(np.percentile(ms, 50)), 2), "p99": round(float(np.percentile(ms, 99)), 2)}


class GestureCount:
    """The gestures a tracking run saw: frames per name, and the held gestures' events.

    Time is the frame's capture time, except for a video file read as fast as it decodes
    (``--fast``), whose frames carry the video's own clock (frame index / fps): a hold is then
    held in the video, not in the decoder's time. Event times count from the first frame."""

    def __init__(self, video_fps: float | None = None) -> None:
        from handteach.hand.gesture_hold import GestureTracker
        from handteach.hand.gestures import GESTURE_NAMES, GestureClassifier

        self.classifier = GestureClassifier()
        self.holds = GestureTracker()
        self.frames: dict[str, int] = dict.fromkeys(GESTURE_NAMES, 0)
        self.fired: list[dict[str, Any]] = []
        self.video_fps = video_fps
        self._t0_s: float | None = None

    def add(self, observation: Any, capture_time_s: float, frame_index: int) -> None:
        t = frame_index / self.video_fps if self.video_fps else capture_time_s
        if self._t0_s is None:
            self._t0_s = t
        result = self.classifier.classify(observation)
        if result is not None:
            for name in result.names:
                self.frames[name] += 1
        for event in self.holds.update(t, result):
            self.fired.append({"name": event.name, "time_s": round(event.time_s - self._t0_s, 3),
                               "frame": frame_index, "confidence": round(event.confidence, 3),
                               "hand": event.handedness})

    def summary(self) -> str:
        seen = ", ".join(f"{name} {n}" for name, n in self.frames.items() if n) or "none"
        fired = ", ".join(f"{e['name']} at {e['time_s']:.2f} s" for e in self.fired) or "none"
        return f"{seen}; held: {fired}"


def run(args: argparse.Namespace) -> int:
    from handteach.tracking.mediapipe_tracker import TrackerThread, TrackResult
    from handteach.tracking.sources import SourceError, VideoSource, open_source

    try:
        source = open_source(args.source, paced=not args.fast, size=args.size)
    except SourceError as exc:
        print(f"handteach track: {exc}", file=sys.stderr)
        return 2
    announce_vr(source, "track")
    latencies: list[float] = []
    video_clock = isinstance(source, VideoSource) and not source.paced
    gestures = GestureCount(getattr(source, "fps", None) if video_clock else None)

    def on_result(result: TrackResult) -> None:
        latencies.append(result.tracked_time_s - result.frame.capture_time_s)
        gestures.add(result.observation, result.frame.capture_time_s, result.frame.index)

    thread = TrackerThread(source, on_result=on_result, lossless=args.fast)
    elapsed = run_tracker(thread, args.duration)
    stats = thread.stats
    result = {
        "source": args.source,
        "frames": stats.tracked,
        "detected": stats.detected,
        "dropped": stats.dropped,
        "dropped_at_start": stats.dropped_at_start,
        "fps": round(stats.tracked / elapsed, 2),
        "latency_ms": _percentiles_ms(latencies),
        # frames per gesture name (a frame counts for every name it shows: pointing is fingers_1
        # too), and the gestures held long enough, with their time from the first frame
        "gestures": gestures.frames,
        "gestures_fired": gestures.fired,
    }
    vr = vr_counts(source)
    if vr is not None:
        # a headset: frames are the page's messages (the reader may skip to the newest one), at
        # the rate they streamed (the time before the headset connected does not count)
        result.update(frames=vr["accepted"], detected=vr["detected"], invalid=vr["invalid"],
                      dropped=vr["dropped"], fps=round(vr["rate_hz"], 2),
                      connections=vr["connections"])
        if vr["last_refusal"]:
            result["last_refusal"] = vr["last_refusal"]
    if thread.error:
        result["error"] = thread.error
    if args.json:
        print(json.dumps(result))
    else:
        lat = result["latency_ms"]
        print(f"source    {args.source}")
        print(f"frames    {result['frames']} tracked; dropped before tracking: {result['dropped']} in steady state, "
              f"{result.get('dropped_at_start', 0)} while the tracker started")
        print(f"with hand {result['detected']}")
        if vr is not None:
            print(f"refused   {vr['invalid']} messages" + (f" (last: {vr['last_refusal']})" if vr["invalid"] else ""))
        print(f"fps       {result['fps']:.1f}")
        start = "arrival" if vr is not None else "capture"
        print(f"latency   {start}→landmarks p50 {lat['p50']} ms, p99 {lat['p99']} ms")
        print(f"gestures  {gestures.summary()}")
        if thread.error:
            print(f"error     {thread.error}")
    return 1 if thread.error else 0
