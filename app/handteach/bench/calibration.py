"""Benchmark ``calibration``: the workspace camera calibrated on the simulator, and the objects
located through it, against the simulator's ground truth; both arms' default scenes.

Per arm: intrinsics from board views held at operator-like poses (``intrinsics_fx_err_pct``:
the focal length against the scene camera's), extrinsics from the board on the table
(``extrinsics_err_mm``, ``extrinsics_err_deg``: the camera's pose against the scene's), then
the cube put at random places and found by its markers through that calibration
(``object_pos_err_mm_p50``/``_max``, ``object_yaw_err_deg_max``; ``objects_found`` of
``placements``: a marker not seen, covered or too small gives no pose). The hand-space fit:
the demo hand calibrated with every prompt, its wrist following the gripper through a known
similarity at the hand-space prompts; ``hand_fit_err_mm`` (worst over those wrist places),
``hand_fit_err_deg`` and ``hand_fit_scale_err_pct`` are the Cartesian fit against it (None:
the fit was refused). Hand-eye: a board plate on the gripper at random arm poses
(``hand_eye_err_mm``, ``hand_eye_err_deg`` against the scene camera; ``hand_eye_refused`` the
reason when the poses disagreed beyond the limits).
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np

ARMS = (("px100", "seed_b"), ("panda", "seed_b_panda"))


def run(options: argparse.Namespace) -> dict[str, Any]:
    from handteach.devices.cameras.sim_calibration import calibrate_in_sim, hand_eye_in_sim, locate_cube_in_sim
    from handteach.devices.cameras.sim_render import SimSceneRenderer
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.tracking.demo_calibration import demo_hand_space_error
    from handteach.vision.extrinsics import ExtrinsicsError
    from handteach.vision.intrinsics import rotation_angle_deg
    from handteach.vision.markers import MarkerObjectPoses

    quick = getattr(options, "quick", False)
    views, placements = (16, 12) if quick else (24, 40)
    rows = []
    for robot, scene_name in ARMS:
        profile, scene = load_profile(robot), load_scene(scene_name)
        camera = scene.camera("workspace")
        started = time.perf_counter()
        with SimSceneRenderer(profile, scene) as renderer:
            calibration = calibrate_in_sim(renderer, camera, np.random.default_rng(0), views=views)
            intr, ext = calibration.intrinsics, calibration.extrinsics
            source = MarkerObjectPoses.for_scene(scene, intr.K, intr.dist, ext.T_camera_to_base, smoothing=1.0)
            located = locate_cube_in_sim(renderer, camera, source, np.random.default_rng(1), placements)
            try:
                hand_eye = hand_eye_in_sim(renderer, camera, intr, np.random.default_rng(4))
                T_eye = hand_eye.extrinsics.T_camera_to_base
                hand_eye_row = {
                    "hand_eye_err_mm": 1000.0 * float(np.linalg.norm(T_eye[:3, 3] - camera.T_camera_to_base()[:3, 3])),
                    "hand_eye_err_deg": rotation_angle_deg(T_eye[:3, :3].T @ camera.T_camera_to_base()[:3, :3]),
                    "hand_eye_poses_seen": hand_eye.poses_seen, "hand_eye_refused": None}
            except ExtrinsicsError as exc:
                hand_eye_row = {"hand_eye_err_mm": None, "hand_eye_err_deg": None, "hand_eye_poses_seen": None,
                                "hand_eye_refused": str(exc)}
        T_true = camera.T_camera_to_base()
        hand = demo_hand_space_error(profile)
        rows.append({
            "robot": robot, "views": calibration.views_kept, "placements": placements,
            "intrinsics_fx_err_pct": 100.0 * (intr.fx / camera.K()[0, 0] - 1.0),
            "intrinsics_rms_px": intr.rms_px,
            "extrinsics_err_mm": 1000.0 * float(np.linalg.norm(ext.T_camera_to_base[:3, 3] - T_true[:3, 3])),
            "extrinsics_err_deg": rotation_angle_deg(ext.T_camera_to_base[:3, :3].T @ T_true[:3, :3]),
            "objects_found": located.found,
            "object_pos_err_mm_p50": statistics.median(located.position_mm) if located.found else None,
            "object_pos_err_mm_max": max(located.position_mm) if located.found else None,
            "object_yaw_err_deg_max": max(located.yaw_deg) if located.found else None,
            "hand_fit_err_mm": None if hand is None else hand.position_mm,
            "hand_fit_err_deg": None if hand is None else hand.rotation_deg,
            "hand_fit_scale_err_pct": None if hand is None else hand.scale_pct,
            **hand_eye_row,
            "seconds": time.perf_counter() - started,
        })
    return {"rows": rows}


def table(result: dict[str, Any]) -> str:
    def f(value: Any, digits: int = 2) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    lines = ["workspace camera calibrated on the simulator (board views → intrinsics → board on the table → "
             "extrinsics), then the cube found by its markers at random places",
             f"  {'arm':<6} {'fx err %':>8} {'ext mm':>7} {'ext °':>6} {'found':>7} {'pos p50':>8} {'pos max':>8} "
             f"{'yaw max':>8} {'eye mm':>7} {'eye °':>6} {'hand mm':>8} {'hand °':>7} {'hand %':>7} {'s':>5}"]
    for r in result["rows"]:
        lines.append(f"  {r['robot']:<6} {r['intrinsics_fx_err_pct']:>+8.3f} {r['extrinsics_err_mm']:>7.2f} "
                     f"{r['extrinsics_err_deg']:>6.3f} {r['objects_found']:>3}/{r['placements']:<3} "
                     f"{f(r['object_pos_err_mm_p50']):>8} {f(r['object_pos_err_mm_max']):>8} "
                     f"{f(r['object_yaw_err_deg_max']):>8} {f(r['hand_eye_err_mm']):>7} "
                     f"{f(r['hand_eye_err_deg'], 3):>6} {f(r['hand_fit_err_mm']):>8} "
                     f"{f(r['hand_fit_err_deg'], 3):>7} {f(r['hand_fit_scale_err_pct'], 3):>7} {r['seconds']:>5.1f}")
    for r in result["rows"]:
        if r.get("hand_eye_refused"):
            lines.append(f"  {r['robot']}: hand-eye refused: {r['hand_eye_refused']}")
    lines.append("  (mm and degrees against the simulator; eye: the camera's pose by hand-eye from a board on the "
                 "gripper; hand: the demo hand's calibrated hand space against its known transform)")
    return "\n".join(lines)
