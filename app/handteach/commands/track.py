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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", metavar="SOURCE", help="webcam:N, a video or image path, or demo")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_source_arguments(parser)


def _percentiles_ms(values_s: list[float]) -> dict[str, float | None]:
    import numpy as np

    if not values_s:
        return {"p50": None, "p99": None}
    ms = np.asarray(values_s) * 1000.0
    return {"p50": round(float(np.percentile(ms, 50)), 2), "p99": round(float(np.percentile(ms, 99)), 2)}


def run(args: argparse.Namespace) -> int:
    from handteach.tracking.mediapipe_tracker import TrackerThread, TrackResult
    from handteach.tracking.sources import SourceError, open_source

    try:
        source = open_source(args.source, paced=not args.fast, size=args.size)
    except SourceError as exc:
        print(f"handteach track: {exc}", file=sys.stderr)
        return 2
    latencies: list[float] = []

    def on_result(result: TrackResult) -> None:
        latencies.append(result.tracked_time_s - result.frame.capture_time_s)

    thread = TrackerThread(source, on_result=on_result, lossless=args.fast)
    elapsed = run_tracker(thread, args.duration)
    stats = thread.stats
    result = {
        "source": args.source,
        "frames": stats.tracked,
        "detected": stats.detected,
        "dropped": stats.dropped,
        "fps": round(stats.tracked / elapsed, 2),
        "latency_ms": _percentiles_ms(latencies),
    }
    if thread.error:
        result["error"] = thread.error
    if args.json:
        print(json.dumps(result))
    else:
        lat = result["latency_ms"]
        print(f"source    {args.source}")
        print(f"frames    {stats.tracked} ({stats.dropped} dropped before tracking)")
        print(f"with hand {stats.detected}")
        print(f"fps       {result['fps']:.1f}")
        print(f"latency   capture→landmarks p50 {lat['p50']} ms, p99 {lat['p99']} ms")
        if thread.error:
            print(f"error     {thread.error}")
    return 1 if thread.error else 0
