"""Benchmark ``latency``: where the live loop's time goes, stage by stage, on a real video.

The video is delivered at its 30 fps like a camera (newest-frame mailbox) through MediaPipe,
the Seed-B mapping and the simulated arm (realtime physics thread); every command sent
carries its stage durations (capture → landmarks → mapping → command sent), and its last stage
ends when the measured joints first show it (half-way there or within 2 mrad, on a later read
of the arm's state). The table gives p50/p99 of each, as the GUI's strip chart does live, and
counts the commands whose effect was never seen (superseded by a later one, held, no motion).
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
    from handteach.teach.latency import STAGES, StateSeen
    from handteach.teach.live import LiveController
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker, TrackerThread, TrackResult
    from handteach.tracking.sources import VideoSource

    max_frames = QUICK_FRAMES if getattr(args, "quick", False) else None
    profile = load_profile("px100")
    device = SimDevice(profile, realtime=True)
    device.connect()
    samples: dict[int, dict[str, float]] = {}     # by command seq
    unseen: dict[str, int] = {}
    try:
        controller = LiveController(device, SeedBMapping(profile=profile))
        controller.add_observer(lambda event: samples.__setitem__(event.seq, dict(event.stages_s)))

        def on_state(seen: StateSeen) -> None:
            if seen.state_s is not None:
                samples.setdefault(seen.seq, {})["state"] = seen.state_s
            else:
                unseen[seen.unseen or "unknown"] = unseen.get(seen.unseen or "unknown", 0) + 1

        controller.add_state_observer(on_state)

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
        controller.hold()     # what is still waiting ends as held, not silently
    finally:
        device.disconnect()
    stages: dict[str, dict[str, float | None]] = {}
    for name in STAGES:
        values = np.array([s[name] for s in samples.values() if name in s]) * 1000.0
        stages[name] = {"p50_ms": round(float(np.percentile(values, 50)), 3) if values.size else None,
                        "p99_ms": round(float(np.percentile(values, 99)), 3) if values.size else None}
    # capture → state seen: only for the commands whose effect was seen
    totals = np.array([sum(s.values()) for s in samples.values() if "state" in s]) * 1000.0
    seen = sum(1 for s in samples.values() if "state" in s)
    return {"video": f"{VIDEO} at {SIZE[0]}x{SIZE[1]}, paced 30 fps", "commands": len(samples),
            "state_seen": seen, "state_unseen": dict(sorted(unseen.items())),
            "seconds": round(elapsed, 1), "stages": stages,
            "total_p50_ms": round(float(np.percentile(totals, 50)), 3) if totals.size else None,
            "total_p99_ms": round(float(np.percentile(totals, 99)), 3) if totals.size else None,
            "load_average_1min": round(os.getloadavg()[0], 2)}


def table(result: dict[str, Any]) -> str:
    from handteach.teach.latency import STAGES

    rows = [("video", result["video"]), ("commands", f"{result['commands']} in {result['seconds']} s")]
    unseen = result.get("state_unseen") or {}
    rows.append(("joints showed the command", f"{result.get('state_seen', '-')}; never: "
                 + (", ".join(f"{n} {k}" for k, n in unseen.items()) or "none")))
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
