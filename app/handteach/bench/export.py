"""Benchmark ``export``: a recording made on the sim, exported as a LeRobot data set and reported.

The Seed-B pick-and-place is recorded through the live loop on the sim's fast clock, then
exported at 30 fps without the camera and with the 320x240 scene camera (TinyRenderer on
the CPU, H.264), and reported as HTML. Keys: record_s, demo_s, frames, export_nocam_s,
export_scene_s, render_ms_per_frame, scene_frames_per_s, report_s, success,
placement_error_mm, camera_px (``--quick``: the first three poses, a 96x72 camera).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any


def run(options: argparse.Namespace) -> dict[str, Any]:
    # imported before the clocks start: the figures are the work, not first imports
    import av  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import pandas  # noqa: F401
    import pyarrow.parquet  # noqa: F401

    from handteach.devices.sim_render import SceneRenderer
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.pick_place import seed_b_pick_and_place_targets
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.runs.sim_recording import record_on_sim
    from handteach.teach.demo_figures import compute_figures
    from handteach.teach.export.lerobot import ExportOptions, LeRobotExporter, NamedDemo
    from handteach.teach.report import build_report
    from handteach.teach.store import read_demonstration

    profile = load_profile("px100")
    targets = seed_b_pick_and_place_targets()
    width_px, height_px = 320, 240
    if getattr(options, "quick", False):
        targets, width_px, height_px = targets[:3], 96, 72
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t = time.perf_counter()
        path = record_on_sim(folder / "pick-place.mcap", 0, targets)
        record_s = time.perf_counter() - t
        demo = read_demonstration(path)
        demos = [NamedDemo("pick-place", demo)]

        t = time.perf_counter()
        summary = LeRobotExporter(profile, ExportOptions(camera="none")).export(demos, folder / "nocam")
        export_nocam_s = time.perf_counter() - t

        def make_renderer(scene: str) -> SceneRenderer:
            return SceneRenderer(profile, scene, width_px, height_px)

        t = time.perf_counter()
        scene_options = ExportOptions(camera="scene", camera_size_px=(width_px, height_px))
        LeRobotExporter(profile, scene_options, make_renderer).export(demos, folder / "scene")
        export_scene_s = time.perf_counter() - t

        renderer = make_renderer("seed_b")
        q = demo.steps[len(demo.steps) // 2].q_rad
        t = time.perf_counter()
        for _ in range(20):
            renderer.render(q, profile.gripper.open_width_m)
        render_ms = (time.perf_counter() - t) / 20 * 1000
        renderer.close()

        t = time.perf_counter()
        figures = compute_figures("pick-place", demo, RobotModel(profile), load_scene("seed_b"))
        build_report([figures])
        report_s = time.perf_counter() - t
    return {"record_s": record_s, "demo_s": demo.duration_s, "frames": summary.frames,
            "export_nocam_s": export_nocam_s, "export_scene_s": export_scene_s,
            "render_ms_per_frame": render_ms, "scene_frames_per_s": summary.frames / export_scene_s,
            "report_s": report_s, "success": figures.success, "camera_px": f"{width_px}x{height_px}",
            "placement_error_mm": None if figures.placement_error_m is None else 1000 * figures.placement_error_m}


def table(result: dict[str, Any]) -> str:
    error = result["placement_error_mm"]
    rows = [
        ("recording (Seed-B pick-and-place, fast clock)", f"{result['record_s']:.2f} s for {result['demo_s']:.1f} s"),
        ("frames at 30 fps", f"{result['frames']}"),
        ("export, no camera", f"{result['export_nocam_s']:.2f} s"),
        (f"export, scene camera {result['camera_px']}", f"{result['export_scene_s']:.2f} s"
                                         f" ({result['scene_frames_per_s']:.1f} frames/s)"),
        ("scene render (TinyRenderer)", f"{result['render_ms_per_frame']:.1f} ms/frame"),
        ("figures + HTML report", f"{result['report_s']:.2f} s"),
        ("pick-and-place success", f"{result['success']}"
                                   + ("" if error is None else f", placement error {error:.1f} mm")),
    ]
    width = max(len(r[0]) for r in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)
