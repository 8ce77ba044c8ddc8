"""Benchmark ``generate``: episodes generated from three demonstrations of the demo hand, per arm.

The part at ±6 cm and ±45°, the destination moved. Each arm's generation runs with one worker and
with two, interleaved (1 2 1 2): success rate over all runs, kept episodes a minute per worker
count (median), the speed-up of two workers over one (median of the pairs' ratios) and the
physics' real-time factor in a worker (simulated time over the worker's wall time).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path
from typing import Any

ARMS = ("px100", "panda")
PLACEMENT_NOISE_M = 0.06
YAW_NOISE_DEG = 45.0


def run(options: argparse.Namespace) -> dict[str, Any]:
    from handteach.runs.generation.campaign import run_generation
    from handteach.runs.generation.plan import GenerateConfig
    from handteach.runs.generation.taught import teach_demonstrations

    quick = getattr(options, "quick", False)
    count = 4 if quick else 20
    order = (1, 2) if quick else (1, 2, 1, 2)
    rows = []
    with tempfile.TemporaryDirectory(prefix="handteach-bench-generate-") as tmp:
        for robot in ARMS:
            sources = teach_demonstrations(robot, Path(tmp) / f"taught-{robot}")
            runs: list[dict[str, Any]] = []
            for i, workers in enumerate(order):
                # a pair (1 worker, 2 workers) generates the same scenes: one seed
                config = GenerateConfig(count=count, out=Path(tmp) / f"{robot}-{i}",
                                        placement_noise_m=PLACEMENT_NOISE_M, yaw_noise_deg=YAW_NOISE_DEG,
                                        move_target=True, seed=100 + i // 2, workers=workers)
                runs.append(run_generation(config, sources).to_json())
            kept = sum(r["kept"] for r in runs)
            attempts = sum(r["attempts"] for r in runs)
            per_minute = {w: statistics.median(r["episodes_per_minute"] for r in runs if r["workers"] == w)
                          for w in sorted(set(order))}
            pairs = [b["episodes_per_minute"] / a["episodes_per_minute"]
                     for a, b in zip(runs[::2], runs[1::2], strict=True) if a["episodes_per_minute"] > 0]
            failures: dict[str, int] = {}
            for r in runs:
                for reason, n in r["failures"].items():
                    failures[reason] = failures.get(reason, 0) + n
            rows.append({"robot": robot, "sources": len(sources), "episodes_per_run": count, "runs": len(runs),
                         "kept": kept, "attempts": attempts, "success_rate": kept / attempts if attempts else 0.0,
                         "failures": failures, "episodes_per_minute": per_minute,
                         "speedup_2_over_1": statistics.median(pairs) if pairs else None,
                         "physics_realtime_factor": statistics.median(
                             r["physics_realtime_factor"] for r in runs if r["physics_realtime_factor"])})
    return {"rows": rows, "placement_noise_m": PLACEMENT_NOISE_M, "yaw_noise_deg": YAW_NOISE_DEG,
            "order": list(order)}


def table(result: dict[str, Any]) -> str:
    lines = [f"generation from 3 demo-hand demonstrations, part ±{result['placement_noise_m'] * 100:.0f} cm and "
             f"±{result['yaw_noise_deg']:.0f}°, destination moved; workers interleaved {result['order']}",
             f"  {'arm':<6} {'kept/tried':>11} {'success':>8} {'1 worker/min':>13} {'2 workers/min':>14} "
             f"{'speed-up':>9} {'physics':>8}  failures"]
    for row in result["rows"]:
        per_minute = row["episodes_per_minute"]
        speedup = "-" if row["speedup_2_over_1"] is None else f"{row['speedup_2_over_1']:.2f}x"
        failures = ", ".join(f"{k} {v}" for k, v in row["failures"].items()) or "none"
        lines.append(f"  {row['robot']:<6} {row['kept']:>5}/{row['attempts']:<5} {100 * row['success_rate']:>7.1f}% "
                     f"{per_minute.get(1, 0.0):>13.1f} {per_minute.get(2, 0.0):>14.1f} {speedup:>9} "
                     f"{row['physics_realtime_factor']:>7.1f}x  {failures}")
    return "\n".join(lines)
