"""Benchmark ``gui``: how long the GUI thread stalls while the window tracks a hand at 30 fps.

The main window runs as an operator would use it: the simulated PX100 (realtime physics
thread), the live Seed-B loop and the camera and 3D views. A precise 10 ms timer on the GUI
thread measures its own lateness: every millisecond it fires late is a millisecond the
window could not repaint or react to a key. Two runs: the demo hand (no MediaPipe) and, when
the reference video is there, the video tracked by MediaPipe at its own 30 fps.

Keys: stall_ms_p50, stall_ms_p99 (of the worse run), frames_shown, rss_mb (peak resident
memory of the process); each run's arm_following_fraction (the share of the measured time
the hand drove the arm; the measurement starts once it does). Goals: stall p99 ≤ 20 ms,
rss ≤ 1200 MB. Needs an X display (the 3D view is OpenGL): run it under ``xvfb-run`` on a
machine without a screen.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

TICK_MS = 10
VIDEO = "dexretargeting_human_hand.mp4"
RUN_S = (20.0, 2.0)          # measurement, warm-up once the source is tracked [s]
QUICK_RUN_S = (5.0, 1.0)
WARMUP_FRAMES = 15           # frames tracked before the warm-up time starts
WARMUP_LIMIT_S = 60.0


def _spin(app: Any, seconds: float) -> None:
    from PySide6 import QtCore

    loop = QtCore.QEventLoop()
    QtCore.QTimer.singleShot(int(seconds * 1000), loop.quit)
    loop.exec()


def _measure(spec: str, seconds: float, warmup_s: float, workspace_camera: str | None = None) -> dict[str, Any]:
    """The window's stalls with ``spec`` as the hand source; with ``workspace_camera``, that camera
    runs too and the whole measurement is recorded (R), its frames written beside the steps."""
    from PySide6 import QtCore, QtWidgets

    from handteach.gui.main_window import MainWindow
    from handteach.gui.settings import GuiSettings

    app = QtWidgets.QApplication.instance()
    window = MainWindow(robot="px100", backend="sim", source=spec, connect=True, start_source=False,
                        settings=GuiSettings(source=spec), remember=False)
    window.loop_videos = True   # the reference video is shorter than warm-up + measurement
    window.start_source(spec)
    window.resize(1500, 900)
    window.show()
    # Warm-up ends when the source has been tracked for a while, not after a fixed time: on a
    # slow machine the model may still be loading after seconds, and its loading would be
    # measured as the window's stalls. It also waits for the arm to follow the hand: a hand
    # already in the activation pose when control starts does not take the arm until it lets
    # go and takes the pose again (the demo hand and the video do so after up to ~15 s), and a
    # still arm spares the control step and the 3D view: a run measured then was a lighter one.
    started_s = time.perf_counter()
    while time.perf_counter() - started_s < WARMUP_LIMIT_S:
        worker = window.tracking_worker
        if worker is not None and worker.frames_tracked >= WARMUP_FRAMES and window.arm_following:
            break
        _spin(app, 0.1)
    tracking_after_s = time.perf_counter() - started_s
    camera_frames = 0
    if workspace_camera is not None:
        window.start_workspace_cameras([workspace_camera])
        deadline = time.perf_counter() + 20.0
        while not window.workspace_camera_panel.running and time.perf_counter() < deadline:
            _spin(app, 0.1)
        window.press_key("r")
    _spin(app, warmup_s)
    frames_before = window.camera_view.frames_shown
    robot_before = window.robot_view.renderer.frames_rendered
    ticks: list[float] = []
    following: list[bool] = []
    timer = QtCore.QTimer()
    timer.setTimerType(QtCore.Qt.TimerType.PreciseTimer)
    timer.setInterval(TICK_MS)

    def tick() -> None:
        ticks.append(time.perf_counter())
        following.append(window.arm_following)

    timer.timeout.connect(tick)
    timer.start()
    _spin(app, seconds)
    timer.stop()
    if workspace_camera is not None:
        window.press_key("r")       # queued to the control thread: wait for it to have ended the recording
        deadline = time.perf_counter() + 10.0
        while window._teach_state != "Idle" and time.perf_counter() < deadline:
            _spin(app, 0.05)
        teach = window.control_worker.live_session.teach
        if teach is not None and teach.wait_recorder_closed(10.0) and teach.last_path is not None:
            from handteach.teach.store import DemoFileError, read_demonstration

            try:
                track = read_demonstration(teach.last_path).cameras.get("workspace")
                camera_frames = track.frames if track is not None else 0
            except DemoFileError:
                camera_frames = 0     # discarded: the hand never took the arm (reported as 0 frames)
    frames = window.camera_view.frames_shown - frames_before
    robot_frames = window.robot_view.renderer.frames_rendered - robot_before
    tracked = window.tracking_worker.frames_tracked if window.tracking_worker is not None else 0
    error = window.camera_view.message
    window.close()
    _spin(app, 0.2)
    lateness = np.clip(np.diff(np.asarray(ticks)) * 1000.0 - TICK_MS, 0.0, None)
    if lateness.size == 0:
        raise RuntimeError("the GUI timer never fired")
    return {
        "source": (spec if spec == "demo" else os.path.basename(spec)) + (
            " + workspace camera recording" if workspace_camera else ""),
        "workspace_camera_frames": camera_frames,
        "seconds": seconds,
        "stall_ms_p50": round(float(np.percentile(lateness, 50)), 2),
        "stall_ms_p99": round(float(np.percentile(lateness, 99)), 2),
        "stall_ms_max": round(float(lateness.max()), 2),
        "frames_shown": int(frames),
        "camera_fps_shown": round(frames / seconds, 1),
        "robot_view_fps": round(robot_frames / seconds, 1),
        "arm_following_fraction": round(float(np.mean(following)), 2),
        "frames_tracked_total": int(tracked),
        "source_message": error,
        "tracking_after_s": round(tracking_after_s, 2),   # tracked, and the arm following
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    from PySide6 import QtCore, QtWidgets

    from handteach.paths import shared_data_path

    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise SystemExit("handteach bench --gui needs a display: run it as  xvfb-run -a handteach bench --gui")
    QtCore.QCoreApplication.setAttribute(QtCore.Qt.ApplicationAttribute.AA_ShareOpenGLContexts)
    sys.setswitchinterval(0.001)   # as handteach gui does
    QtWidgets.QApplication.instance() or QtWidgets.QApplication(["handteach-bench"])
    from handteach.gui.gui_thread_gc import collect_garbage_on_gui_thread

    collect_garbage_on_gui_thread()   # as the application does
    quick = bool(getattr(args, "quick", False))
    seconds, warmup_s = QUICK_RUN_S if quick else RUN_S
    from handteach.native_output import native_stdout_to_stderr

    with native_stdout_to_stderr():     # PyBullet's URDF warnings would break --json
        runs = [_measure("demo", seconds, warmup_s)]
        video = shared_data_path() / VIDEO
        if video.is_file():
            runs.append(_measure(str(video), seconds, warmup_s))
            import tempfile

            from handteach.bench.workspace_camera import make_camera_video

            with tempfile.TemporaryDirectory(prefix="handteach-bench-gui-") as tmp:
                camera = make_camera_video(Path(tmp) / "workspace.mp4", seconds + warmup_s + 40.0)
                # the recording goes to a folder of its own, not the operator's library
                before = os.environ.get("HANDTEACH_DATA_DIR")
                os.environ["HANDTEACH_DATA_DIR"] = str(Path(tmp) / "data")
                try:
                    runs.append(_measure(str(video), seconds, warmup_s, workspace_camera=str(camera)))
                finally:
                    if before is None:
                        os.environ.pop("HANDTEACH_DATA_DIR", None)
                    else:
                        os.environ["HANDTEACH_DATA_DIR"] = before
    worst = max(runs, key=lambda r: r["stall_ms_p99"])
    return {
        "stall_ms_p50": worst["stall_ms_p50"],
        "stall_ms_p99": worst["stall_ms_p99"],
        "frames_shown": sum(r["frames_shown"] for r in runs),
        "rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        "runs": runs,
    }


def table(result: dict[str, Any]) -> str:
    rows = [
        ("GUI stall p50 / p99 (goal p99 ≤ 20 ms)", f"{result['stall_ms_p50']} / {result['stall_ms_p99']} ms"),
        ("frames shown (all runs)", str(result["frames_shown"])),
        ("peak RSS (goal ≤ 1200 MB)", f"{result['rss_mb']} MB"),
    ]
    for r in result["runs"]:
        rows.append((f"  {r['source']}, {r['seconds']:.0f} s",
                     f"stall p50 {r['stall_ms_p50']} / p99 {r['stall_ms_p99']} / max {r['stall_ms_max']} ms; "
                     f"camera {r['camera_fps_shown']} fps, 3D {r['robot_view_fps']} fps; "
                     f"arm following {r['arm_following_fraction']:.0%} of the time; "
                     f"measured from {r['tracking_after_s']} s (tracked, arm following)"
                     + (f"; {r['workspace_camera_frames']} camera frames recorded"
                        if r.get("workspace_camera_frames") else "")))
        if r["source_message"]:
            rows.append(("    source", str(r["source_message"])))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
