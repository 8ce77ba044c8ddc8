"""Benchmark ``tracking``: MediaPipe alone vs the whole live pipeline, on a real video.

All phases run in one call on dexretargeting_human_hand.mp4 resized to 640x360:

1. MediaPipe alone: frames decoded one at a time, only ``track()`` is timed → fps.
2. The pipeline at full speed: decode (capture thread) → track → filter → features →
   Seed-B mapping → ``move_to`` on the simulated arm (realtime physics thread), every frame
   (lossless mailbox) → pipeline fps and the ratio to (1).
3. The pipeline live: the same, with frames delivered at the video's 30 fps like a camera
   and the newest-frame mailbox → capture→command latency p50/p99 (what an operator feels).
   The full-speed run's latency is reported too: there each frame also waits in the mailbox
   while the previous one is tracked.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

VIDEO = "dexretargeting_human_hand.mp4"
SIZE = (640, 360)
QUICK_FRAMES = 150
ROUNDS = 5   # pairs of (MediaPipe alone, pipeline): the median of five rides out a neighbour's burst


def _video_path() -> Path:
    from handteach.paths import shared_data_path

    path = shared_data_path() / VIDEO
    if not path.is_file():
        raise FileNotFoundError(f"benchmark video not found: {path} (set HANDTEACH_SHARED_DATA)")
    return path


def _mediapipe_alone(path: Path, max_frames: int | None) -> dict[str, Any]:
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker
    from handteach.tracking.sources import VideoSource

    times_s: list[float] = []
    detected = 0
    with MediaPipeTracker() as tracker, VideoSource(path, paced=False, size=SIZE, max_frames=max_frames) as src:
        tracker.load()
        for frame in src:
            t0 = time.perf_counter()
            obs = tracker.track(frame)
            times_s.append(time.perf_counter() - t0)
            detected += obs is not None
    total = float(np.sum(times_s))
    return {"frames": len(times_s), "detected": detected, "fps": len(times_s) / total,
            "median_ms": float(np.median(times_s) * 1000)}


def _pipeline(path: Path, max_frames: int | None, paced: bool) -> dict[str, Any]:
    from handteach.devices.sim import SimDevice
    from handteach.mapping.seed_b import SeedBMapping
    from handteach.robot.profile import load_profile
    from handteach.teach.live import LiveController
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker, TrackerThread, TrackResult
    from handteach.tracking.sources import VideoSource

    profile = load_profile("px100")
    device = SimDevice(profile, realtime=True)
    device.connect()
    try:
        controller = LiveController(device, SeedBMapping(profile=profile))

        def on_result(result: TrackResult) -> None:
            controller.step(result.observation)

        tracker = MediaPipeTracker()
        tracker.load()
        source = VideoSource(path, paced=paced, size=SIZE, max_frames=max_frames)
        thread = TrackerThread(source, tracker, on_result=on_result, lossless=not paced)
        t0 = time.perf_counter()
        thread.start()
        thread.wait()
        elapsed = time.perf_counter() - t0
        thread.stop()
        if thread.error:
            raise RuntimeError(thread.error)
        s = controller.stats
        return {"frames": thread.stats.tracked, "dropped": thread.stats.dropped,
                "fps": thread.stats.tracked / elapsed, "commands": s.commands, "latency_ms": s.latency_ms()}
    finally:
        device.disconnect()


def _paced_720p(path: Path, max_frames: int | None) -> dict[str, Any]:
    """`handteach track` on the full-size clip paced at its 30 fps: what a camera user sees."""
    from handteach.tracking.mediapipe_tracker import TrackerThread
    from handteach.tracking.sources import VideoSource

    thread = TrackerThread(VideoSource(path, paced=True, max_frames=max_frames))
    thread.start()
    thread.wait()
    thread.stop()
    if thread.error:
        raise RuntimeError(thread.error)
    s = thread.stats
    return {"captured": s.captured, "tracked": s.tracked, "dropped": s.dropped, "dropped_at_start": s.dropped_at_start}


def run(args: argparse.Namespace) -> dict[str, Any]:
    import os

    path = _video_path()
    quick = getattr(args, "quick", False)
    max_frames = QUICK_FRAMES if quick else None
    # MediaPipe alone and the full-speed pipeline alternate (A B A B …) and the ratio is the
    # median of the pairs' ratios: the other processes of a shared 2-core machine come and go,
    # and MediaPipe alone itself varies by a third between runs.
    alone_runs, full_runs = [], []
    for _ in range(1 if quick else ROUNDS):
        alone_runs.append(_mediapipe_alone(path, max_frames))
        full_runs.append(_pipeline(path, max_frames, paced=False))
    ratios = [f["fps"] / a["fps"] for a, f in zip(alone_runs, full_runs, strict=True)]
    live = _pipeline(path, max_frames, paced=True)
    paced = _paced_720p(path, max_frames)
    rnd = lambda d: {k: (round(v, 2) if v is not None else None) for k, v in d.items()}  # noqa: E731
    return {
        "video": f"{VIDEO} at {SIZE[0]}x{SIZE[1]}",
        "frames": alone_runs[0]["frames"],
        "detected": alone_runs[0]["detected"],
        "rounds": len(alone_runs),
        "mediapipe_fps": round(float(np.median([r["fps"] for r in alone_runs])), 2),
        "mediapipe_fps_runs": [round(r["fps"], 1) for r in alone_runs],
        "mediapipe_median_ms": round(float(np.median([r["median_ms"] for r in alone_runs])), 2),
        "pipeline_fps": round(float(np.median([r["fps"] for r in full_runs])), 2),
        "pipeline_fps_runs": [round(r["fps"], 1) for r in full_runs],
        "ratio": round(float(np.median(ratios)), 3),
        "ratio_runs": [round(r, 3) for r in ratios],
        "latency_ms": rnd(live["latency_ms"]),
        "live_commands": live["commands"],
        "live_dropped": live["dropped"],
        "latency_full_speed_ms": rnd(full_runs[-1]["latency_ms"]),
        "paced_720p": paced,
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def table(result: dict[str, Any]) -> str:
    import os

    lat, full = result["latency_ms"], result["latency_full_speed_ms"]
    rows = [
        ("video", result["video"]),
        ("frames (with a hand)", f"{result['frames']} ({result['detected']}), {result['rounds']} interleaved pairs"),
        ("MediaPipe alone", f"{result['mediapipe_fps']:.1f} fps median (runs {result['mediapipe_fps_runs']}; "
                            f"{result['mediapipe_median_ms']:.1f} ms a frame)"),
        ("pipeline, full speed", f"{result['pipeline_fps']:.1f} fps median (runs {result['pipeline_fps_runs']})"),
        ("ratio, median of pairs (goal ≥ 0.9)", f"{result['ratio']:.3f} (pairs {result['ratio_runs']})"),
        ("capture→command, live 30 fps", f"p50 {lat['p50']} ms, p99 {lat['p99']} ms (goal ≤ 16 / ≤ 35)"),
        ("  live: commands, dropped", f"{result['live_commands']}, {result['live_dropped']}"),
        ("capture→command, full speed", f"p50 {full['p50']} ms, p99 {full['p99']} ms"),
        ("720p paced at 30 fps: dropped (goal ≤ 3)",
         f"{result['paced_720p']['dropped']} steady, {result['paced_720p']['dropped_at_start']} at start, "
         f"of {result['paced_720p']['captured']}"),
        ("machine load (1 min)", f"{result['load_average_1min']} on {os.cpu_count()} cores"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
