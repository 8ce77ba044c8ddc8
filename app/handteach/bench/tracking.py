"""Benchmark ``tracking``: MediaPipe alone vs the whole live pipeline, on a real video.

All phases run in one call on dexretargeting_human_hand.mp4 resized to 640x360:

1. The ratio, in interleaved pairs: the clip is cut into ``SEGMENTS`` pieces, and each piece
   is run twice in a row, by MediaPipe alone and by the pipeline (the order alternates from
   pair to pair), for ``PASSES`` passes over the clip. The ratio is the median of the pairs'
   fps ratios.
   - MediaPipe alone: frames decoded one at a time, only ``track()`` is timed.
   - The pipeline at full speed: decode (capture thread) → track → filter → features →
     Seed-B mapping → ``move_to`` on the simulated arm (realtime physics thread), every frame
     (lossless mailbox); timed from the first result's control step to the last one's.
   Both leave out each piece's first frame (a fresh tracker's first frame runs the palm
   detector) and the set-up (model load, the arm's connect, the video's open and seek).
   Why short pieces: on a shared 2-core machine the speed of MediaPipe alone moves by a third
   within seconds (58-101 fps on consecutive pieces of one run), and a pair of whole-clip runs
   20 s long saw different machines; a pair of pieces 3 s long compares the two on nearly the
   same machine, and many pairs give a median that holds still.
2. The pipeline live: the whole clip with frames delivered at the video's 30 fps like a camera
   and the newest-frame mailbox → capture→command latency p50/p99 (what an operator feels).
   The full-speed pairs' latency is reported too: there each frame also waits in the mailbox
   while the previous one is tracked.
3. `handteach track` on the full-size clip paced at 30 fps: frames dropped, at start and after.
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
SEGMENTS = 6        # pieces of the clip (~100 frames, ~1.5 s of tracking each)
PASSES = 4          # over the clip: 24 interleaved pairs


def _video_path() -> Path:
    from handteach.paths import shared_data_path

    path = shared_data_path() / VIDEO
    if not path.is_file():
        raise FileNotFoundError(f"benchmark video not found: {path} (set HANDTEACH_SHARED_DATA)")
    return path


def _frame_count(path: Path) -> int:
    from handteach.tracking.sources import VideoSource

    with VideoSource(path, paced=False) as source:
        return source.frame_count


def _pieces(frame_count: int, quick: bool) -> list[tuple[int, int]]:
    """(first frame, frames) of each piece: the whole clip in ``SEGMENTS`` near-equal pieces."""
    if quick:
        return [(0, min(QUICK_FRAMES, frame_count))]
    bounds = np.linspace(0, frame_count, SEGMENTS + 1).round().astype(int)
    return [(int(a), int(b - a)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _mediapipe_alone(path: Path, start: int, frames: int) -> dict[str, Any]:
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker
    from handteach.tracking.sources import VideoSource

    times_s: list[float] = []
    detected = 0
    with MediaPipeTracker() as tracker, VideoSource(path, paced=False, size=SIZE, max_frames=frames,
                                                    start_frame=start) as src:
        tracker.load()
        for frame in src:
            t0 = time.perf_counter()
            obs = tracker.track(frame)
            times_s.append(time.perf_counter() - t0)
            detected += obs is not None
    steady_s = times_s[1:]
    return {"frames": len(times_s), "detected": detected, "fps": len(steady_s) / float(np.sum(steady_s)),
            "median_ms": float(np.median(steady_s) * 1000)}


def _pipeline(path: Path, start: int, frames: int | None, paced: bool) -> dict[str, Any]:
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
        stepped_s: list[float] = []     # when each result's control step ended

        def on_result(result: TrackResult) -> None:
            controller.step(result.observation)
            stepped_s.append(time.perf_counter())

        tracker = MediaPipeTracker()
        tracker.load()
        source = VideoSource(path, paced=paced, size=SIZE, max_frames=frames, start_frame=start)
        thread = TrackerThread(source, tracker, on_result=on_result, lossless=not paced)
        thread.start()
        thread.wait()
        thread.stop()
        if thread.error:
            raise RuntimeError(thread.error)
        if len(stepped_s) < 2:
            raise RuntimeError(f"the pipeline delivered {len(stepped_s)} results of {frames} frames")
        s = controller.stats
        return {"frames": thread.stats.tracked, "dropped": thread.stats.dropped,
                "fps": (len(stepped_s) - 1) / (stepped_s[-1] - stepped_s[0]), "commands": s.commands,
                "latencies_s": list(s.latencies_s), "latency_ms": s.latency_ms()}
    finally:
        device.disconnect()


def _percentiles_ms(latencies_s: list[float]) -> dict[str, float | None]:
    if not latencies_s:
        return {"p50": None, "p99": None}
    values = np.asarray(latencies_s) * 1000.0
    return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99))}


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
    pieces = _pieces(_frame_count(path), quick)
    alone_runs, full_runs = [], []
    for pair in range(PASSES * len(pieces) if not quick else 1):
        start, frames = pieces[pair % len(pieces)]
        # the order alternates (A B, B A, …): a machine slowing down or speeding up over a pair
        # favours neither side
        if pair % 2 == 0:
            alone_runs.append(_mediapipe_alone(path, start, frames))
            full_runs.append(_pipeline(path, start, frames, paced=False))
        else:
            full_runs.append(_pipeline(path, start, frames, paced=False))
            alone_runs.append(_mediapipe_alone(path, start, frames))
    ratios = [f["fps"] / a["fps"] for a, f in zip(alone_runs, full_runs, strict=True)]
    max_frames = QUICK_FRAMES if quick else None
    live = _pipeline(path, 0, max_frames, paced=True)
    paced = _paced_720p(path, max_frames)
    first_pass = alone_runs[: len(pieces)]
    rnd = lambda d: {k: (round(v, 2) if v is not None else None) for k, v in d.items()}  # noqa: E731
    q1, q3 = np.percentile(ratios, [25, 75])
    return {
        "video": f"{VIDEO} at {SIZE[0]}x{SIZE[1]}",
        "frames": sum(r["frames"] for r in first_pass),
        "detected": sum(r["detected"] for r in first_pass),
        "pieces": len(pieces),
        "rounds": len(alone_runs),
        "mediapipe_fps": round(float(np.median([r["fps"] for r in alone_runs])), 2),
        "mediapipe_fps_range": [round(min(r["fps"] for r in alone_runs), 1),
                                round(max(r["fps"] for r in alone_runs), 1)],
        "mediapipe_median_ms": round(float(np.median([r["median_ms"] for r in alone_runs])), 2),
        "pipeline_fps": round(float(np.median([r["fps"] for r in full_runs])), 2),
        "pipeline_fps_range": [round(min(r["fps"] for r in full_runs), 1),
                               round(max(r["fps"] for r in full_runs), 1)],
        "ratio": round(float(np.median(ratios)), 3),
        "ratio_quartiles": [round(float(q1), 3), round(float(q3), 3)],
        "ratio_runs": [round(r, 3) for r in ratios],
        "latency_ms": rnd(live["latency_ms"]),
        "live_commands": live["commands"],
        "live_dropped": live["dropped"],
        "latency_full_speed_ms": rnd(_percentiles_ms([x for r in full_runs for x in r["latencies_s"]])),
        "paced_720p": paced,
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def table(result: dict[str, Any]) -> str:
    import os

    lat, full = result["latency_ms"], result["latency_full_speed_ms"]
    lo_a, hi_a = result["mediapipe_fps_range"]
    lo_p, hi_p = result["pipeline_fps_range"]
    q1, q3 = result["ratio_quartiles"]
    rows = [
        ("video", result["video"]),
        ("frames (with a hand)", f"{result['frames']} ({result['detected']}) in {result['pieces']} pieces, "
                                 f"{result['rounds']} interleaved pairs"),
        ("MediaPipe alone", f"{result['mediapipe_fps']:.1f} fps median (pairs {lo_a}–{hi_a}; "
                            f"{result['mediapipe_median_ms']:.1f} ms a frame)"),
        ("pipeline, full speed", f"{result['pipeline_fps']:.1f} fps median (pairs {lo_p}–{hi_p})"),
        ("ratio, median of pairs (goal ≥ 0.9)",
         f"{result['ratio']:.3f} (quartiles {q1:.3f}–{q3:.3f}, pairs {min(result['ratio_runs']):.3f}–"
         f"{max(result['ratio_runs']):.3f})"),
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
