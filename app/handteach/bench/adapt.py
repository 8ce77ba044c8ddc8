"""Benchmark ``adapt``: plain and adapted replay with the parts moved, both arms.

Seed B's experiment with the parts moved: one demonstration per arm taught by the demo hand, then
replayed in the physics simulator with the cube (its platform with it) shifted by up to 0, 2, 4
and 6 cm and turned by up to ±45°, the destination shifted as far, each placement replayed as
recorded and adapted to the objects (the same placements for both: drawn from one seed).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

NOISES_M = (0.0, 0.02, 0.04, 0.06)
YAW_NOISE_DEG = 45.0
ARMS = (("px100", "seed_b"), ("panda", "seed_b_panda"))


def _teach(robot: str, scene_name: str, folder: Path) -> Any:
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.runs.validation import record_cartesian_demonstration, record_demonstration
    from handteach.teach.store import read_demonstration

    profile, scene = load_profile(robot), load_scene(scene_name)
    if profile.dof >= 6:
        path, _, _ = record_cartesian_demonstration(profile, scene, folder)
    else:
        path, _ = record_demonstration(profile, scene, folder)
    return read_demonstration(Path(path))


def run(options: argparse.Namespace) -> dict[str, Any]:
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.runs.validation import replay_and_judge
    from handteach.teach.playback import PlaybackOptions

    cycles = 2 if getattr(options, "quick", False) else 10
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="handteach-bench-adapt-") as tmp:
        for robot, scene_name in ARMS:
            demo = _teach(robot, scene_name, Path(tmp) / robot)
            profile, scene = load_profile(robot), load_scene(scene_name)
            for noise_m in NOISES_M:
                row: dict[str, Any] = {"robot": robot, "noise_m": noise_m, "yaw_noise_deg": YAW_NOISE_DEG,
                                       "cycles": cycles}
                for adapt in (False, True):
                    start = time.perf_counter()
                    results, _ = replay_and_judge(demo, profile, scene, cycles, PlaybackOptions(), noise_m, seed=7,
                                                  yaw_noise_deg=YAW_NOISE_DEG, move_target=True, adapt=adapt)
                    placed = [c.placement_error_mm for c in results if c.outcome in ("success", "outside_target")]
                    key = "adapted" if adapt else "plain"
                    row[key] = {"successes": sum(1 for c in results if c.outcome == "success"),
                                "refused": sum(1 for c in results if c.outcome == "refused"),
                                "error_mm_mean": float(np.mean(placed)) if placed else None,
                                "wall_s": time.perf_counter() - start}
                rows.append(row)
    return {"rows": rows, "cycles": cycles, "timing": "recorded"}


def table(result: dict[str, Any]) -> str:
    lines = [f"plain and adapted replay, {result['cycles']} cycles per row, cube ±{YAW_NOISE_DEG:.0f}° and the "
             "destination moved as far as the cube (recorded pace)",
             f"  {'arm':<6} {'noise':>6}  {'plain':>9} {'err mm':>7}  {'adapted':>9} {'err mm':>7} {'refused':>7}"]
    for row in result["rows"]:
        plain, adapted = row["plain"], row["adapted"]

        def err(part: dict[str, Any]) -> str:
            return "-" if part["error_mm_mean"] is None else f"{part['error_mm_mean']:.1f}"

        lines.append(f"  {row['robot']:<6} {row['noise_m'] * 100:>4.0f} cm  "
                     f"{plain['successes']:>4}/{row['cycles']:<4} {err(plain):>7}  "
                     f"{adapted['successes']:>4}/{row['cycles']:<4} {err(adapted):>7} {adapted['refused']:>7}")
    return "\n".join(lines)
