"""Benchmark ``latency``: where the live loop's time goes, stage by stage, on a real video.

The video is delivered at its 30 fps like a camera (newest-frame mailbox) through MediaPipe,
the Seed-B mapping and the simulated arm (realtime physics thread); every command sent
carries its stage durations (capture → landmarks → mapping → command sent → device state
read back), and the table gives p50/p99 of each, as the GUI's strip chart does live.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from handteach.bench.tracking import QUICK_FRAMES, SIZE, VIDEO, _video_path


def run(args: argparse.Namespace) -> dict[str, Any]:
    import os

    from handteach.devices.sim import SimDevice
    from handteach.mapping.seed_b import SeedBMapping
    from handteach.robot.profile import load_profile
    from handteach.teach.latency import STAGES
    from handteach.teach.live import LiveController
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker, TrackerThread, TrackResult
    from handteach.tracking.sources import VideoSource

    max_frames = QUICK_FRAMES if getattr(args, "quick", False) else None
    profile = load_profile("px100")
    device = SimDevice(profile, realtime=True)
    device.connect()
    samples: list[dict[str, float]] = []
    try:
        controller = LiveController(device, SeedBMapping(profile=profile))
        controller.add_observer(lambda event: samples.append(dict(event.stages_s)))

        def on_result(result: TrackResult) -> None:
            controller.step(result.observation)

        tracker = MediaPipeTracker()
        tracker.load()
        source = VideoSource(_video_path(), paced=True, size=SIZE, max_frames=max_frames)
        thread = TrackerThread(source, tracker, on_result=on_result)
        t0 = time.perf_counter()
        thread.start()
        thread.wait()
        elapsed = time.perf_counter() - t0
        thread.stop()
        if thread.error:
            raise RuntimeError(thread.error)
    finally:
        device.disconnect()
    stages: dict[str, dict[str, float | None]] = {}
    for name in STAGES:
        values = np.array([s[name] for s in samples if name in s]) * 1000.0
        stages[name] = {"p50_ms": round(float(np.percentile(values, 50)), 3) if values.size else None,
                        "p99_ms": round(float(np.percentile(values, 99)), 3) if values.size else None}
    totals = np.array([sum(s.values()) for s in samples]) * 1000.0
    return {"video": f"{VIDEO} at {SIZE[0]}x{SIZE[1]}, paced 30 fps", "commands": len(samples),
            "seconds": round(elapsed, 1), "stages": stages,
            "total_p50_ms": round(float(np.percentile(totals, 50)), 3) if totals.size else None,
            "total_p99_ms": round(float(np.percentile(totals, 99)), 3) if totals.size else None,
            "load_average_1min": round(os.getloadavg()[0], 2)}


def table(result: dict[str, Any]) -> str:
    from handteach.teach.latency import STAGES

    rows = [("video", result["video"]), ("commands", f"{result['commands']} in {result['seconds']} s")]
    rows.append(("stage", "p50 ms    p99 ms"))
    for name, figures in result["stages"].items():
        p50, p99 = figures["p50_ms"], figures["p99_ms"]
        text = "-" if p50 is None else f"{p50:8.2f}  {p99:8.2f}"
        rows.append((f"{name} ({STAGES[name].split(' (')[0]})", text))
    if result["total_p50_ms"] is not None:
        rows.append(("capture → state seen", f"{result['total_p50_ms']:8.2f}  {result['total_p99_ms']:8.2f}"))
    rows.append(("machine load (1 min)", f"{result['load_average_1min']}"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
