"""Benchmark ``workspace_camera``: what recording a 640x480 workspace camera at 30 Hz costs.

1. Frames stored: a 62 s recording (steps at 30 Hz) with a 640x480, 30 fps video file as the
   workspace camera (decoded at its rate, compressed, written to the MCAP) while the live pipeline
   tracks the reference hand video at its 30 fps; the frames stored over the first 60 s are
   counted (goal ≥ 1790).
2. Hand tracking with and without the camera, interleaved: the tracking section's pieces of the
   reference clip, each run by MediaPipe alone, by the whole pipeline, and by the pipeline while
   the camera records to a file beside it (the order rotates from piece to piece). Each
   pipeline's fps over MediaPipe's fps is a ratio; the camera's cost is the ratio with it over
   the ratio without (goal: ≥ 0.95, i.e. a slowdown ≤ 5 %; and the ratio with the camera ≥ 0.9).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

CAMERA_SIZE = (640, 480)
CAMERA_FPS = 30
RECORD_S = 62.0
COUNT_S = 60.0
QUICK_RECORD_S = 8.0


def make_camera_video(out: Path, seconds: float) -> Path:
    """A 640x480, 30 fps clip of the reference video (looped) to stand for a workspace camera."""
    import cv2

    from handteach.bench.tracking import _video_path

    source = cv2.VideoCapture(str(_video_path()))
    frames = []
    while len(frames) < 300:
        ok, image = source.read()
        if not ok:
            break
        frames.append(cv2.resize(image, CAMERA_SIZE, interpolation=cv2.INTER_AREA))
    source.release()
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), CAMERA_FPS, CAMERA_SIZE)
    total = int(seconds * CAMERA_FPS) + CAMERA_FPS
    for k in range(total):
        # forth and back: no jump where the loop closes
        period = 2 * len(frames) - 2
        i = k % period
        writer.write(frames[i if i < len(frames) else period - i])
    writer.release()
    return out


@contextlib.contextmanager
def recording_camera(video: Path, folder: Path, step_every_s: float | None = None) -> Iterator[dict[str, Any]]:
    """The camera capturing from ``video`` into a demonstration file, as while recording
    (``step_every_s``: steps written beside it at that period, as the live loop writes them)."""
    from handteach.devices.cameras.capture import CameraCapture
    from handteach.devices.cameras.opencv_camera import VideoFileCamera
    from handteach.teach.demonstration import DemoInfo, DemoStep
    from handteach.teach.store import DemoWriter

    info = DemoInfo("px100", ("waist", "shoulder", "elbow", "wrist_angle"), "bench", "2026-01-01T00:00:00Z")
    writer = DemoWriter(folder / f"camera-{time.monotonic_ns()}.mcap", info)
    capture = CameraCapture(VideoFileCamera(video), "workspace")
    t0 = time.monotonic()
    writer.add_step(DemoStep(0.0, np.zeros(4), False))
    capture.add_sink(lambda frame: writer.add_camera_frame(frame.capture_time_s - t0, frame, float(CAMERA_FPS)))
    capture.start()
    figures: dict[str, Any] = {"path": writer.path}
    stepping = threading.Event()

    def steps() -> None:
        assert step_every_s is not None
        while not stepping.wait(step_every_s):
            writer.add_step(DemoStep(time.monotonic() - t0, np.zeros(4), False))

    stepper = threading.Thread(target=steps, name="bench-steps", daemon=True)
    if step_every_s is not None:
        stepper.start()
    try:
        yield figures
    finally:
        stepping.set()
        if stepper.is_alive():
            stepper.join()
        capture.stop()
        writer.add_step(DemoStep(max(time.monotonic() - t0, 0.001), np.zeros(4), False))
        writer.close()
        figures.update(frames=writer.camera_frames_written, dropped=sum(writer.camera_dropped().values()))


def _stored_over_first(path: Path, seconds: float) -> dict[str, Any]:
    from handteach.teach.store import read_demonstration

    demo = read_demonstration(path)
    track = demo.cameras.get("workspace")
    times = np.asarray(track.times_s if track else [], dtype=float)
    t0 = demo.steps[0].t_s
    integrity = demo.integrity().cameras[0].to_json() if demo.integrity().cameras else {}
    return {"frames_first_60s": int(np.sum((times >= t0) & (times < t0 + seconds))),
            "frames_total": int(len(times)), "recording_s": round(demo.duration_s, 2), "integrity": integrity}


def _record(video: Path, folder: Path, seconds: float) -> dict[str, Any]:
    """A recording of ``seconds``: the camera into a demonstration file while the live pipeline
    tracks the reference hand video at its 30 fps (again and again until the time is up)."""
    from handteach.bench.tracking import _pipeline, _video_path

    hand = _video_path()
    started = time.monotonic()
    passes = 0
    with recording_camera(video, folder, step_every_s=1 / 30) as figures:
        while time.monotonic() - started < seconds:
            _pipeline(hand, 0, None, paced=True)
            passes += 1
    stored = _stored_over_first(figures["path"], min(COUNT_S, seconds - 2.0))
    return {**stored, "capture": {"frames": figures["frames"], "dropped": figures["dropped"]},
            "hand_video_passes": passes}


def run(args: argparse.Namespace) -> dict[str, Any]:
    from handteach.bench.tracking import _frame_count, _mediapipe_alone, _pieces, _pipeline, _video_path
    from handteach.native_output import native_stdout_to_stderr

    quick = bool(getattr(args, "quick", False))
    record_s = QUICK_RECORD_S if quick else RECORD_S
    with tempfile.TemporaryDirectory(prefix="handteach-bench-camera-") as tmp, native_stdout_to_stderr():
        folder = Path(tmp)
        video = make_camera_video(folder / "workspace.mp4", max(record_s, 40.0) + 10.0)
        recorded = _record(video, folder, record_s)
        path = _video_path()
        pieces = _pieces(_frame_count(path), quick)
        rounds = len(pieces) * (2 if not quick else 1)
        alone, plain, with_camera, camera_runs = [], [], [], []
        for k in range(rounds):
            start, frames = pieces[k % len(pieces)]
            order = [("alone", "plain", "camera"), ("plain", "camera", "alone"), ("camera", "alone", "plain")][k % 3]
            for kind in order:
                if kind == "alone":
                    alone.append(_mediapipe_alone(path, start, frames))
                elif kind == "plain":
                    plain.append(_pipeline(path, start, frames, paced=False))
                else:
                    with recording_camera(video, folder) as figures:
                        with_camera.append(_pipeline(path, start, frames, paced=False))
                    camera_runs.append(figures)
    ratio_plain = [p["fps"] / a["fps"] for a, p in zip(alone, plain, strict=True)]
    ratio_camera = [c["fps"] / a["fps"] for a, c in zip(alone, with_camera, strict=True)]
    cost = [c / p for p, c in zip(ratio_plain, ratio_camera, strict=True)]
    return {
        "camera": f"{CAMERA_SIZE[0]}x{CAMERA_SIZE[1]} at {CAMERA_FPS} fps (a video file, decoded at its rate)",
        "record_s": record_s,
        "recorded": recorded,
        "rounds": rounds,
        "ratio_without_camera": round(float(np.median(ratio_plain)), 3),
        "ratio_with_camera": round(float(np.median(ratio_camera)), 3),
        "ratio_with_camera_min": round(float(min(ratio_camera)), 3),
        "with_over_without": round(float(np.median(cost)), 3),
        "with_over_without_runs": [round(x, 3) for x in cost],
        "camera_frames_during_pairs": sum(r["frames"] for r in camera_runs),
        "camera_dropped_during_pairs": sum(r["dropped"] for r in camera_runs),
        "mediapipe_fps": round(float(np.median([a["fps"] for a in alone])), 1),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def table(result: dict[str, Any]) -> str:
    rec = result["recorded"]
    window = min(COUNT_S, result["record_s"] - 2.0)
    rows = [
        ("workspace camera", result["camera"]),
        (f"frames stored in the first {window:.0f} s (goal ≥ {int(window * 30 - 10)})",
         f"{rec['frames_first_60s']} ({rec['frames_total']} in {rec['recording_s']} s; "
         f"gaps {rec['integrity'].get('gaps')}, dropped {rec['integrity'].get('dropped')})"),
        ("pipeline / MediaPipe without the camera", f"{result['ratio_without_camera']:.3f}"),
        ("pipeline / MediaPipe with the camera (goal ≥ 0.9)",
         f"{result['ratio_with_camera']:.3f} (lowest piece {result['ratio_with_camera_min']:.3f})"),
        ("with / without, median of pieces (goal ≥ 0.95)",
         f"{result['with_over_without']:.3f} (pieces {min(result['with_over_without_runs']):.3f}–"
         f"{max(result['with_over_without_runs']):.3f}, {result['rounds']} rounds)"),
        ("camera frames written during the pieces", f"{result['camera_frames_during_pairs']}, "
                                                    f"dropped {result['camera_dropped_during_pairs']}"),
        ("MediaPipe alone", f"{result['mediapipe_fps']} fps median"),
        ("machine load (1 min)", f"{result['load_average_1min']} on {os.cpu_count()} cores"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
