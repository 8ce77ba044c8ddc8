"""``handteach robots``: the arms found in robots/ and their joint limits."""

from __future__ import annotations

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args: argparse.Namespace) -> int:
    import numpy as np  # here, not at the top: every command's parser imports this module

    from handteach.robot.profile import available_robots, load_profile

    rows = []
    for name in available_robots():
        p = load_profile(name)
        rows.append({
            "name": p.name, "display_name": p.display_name, "dof": p.dof, "joints": list(p.arm_joints),
            "lower_deg": np.degrees(p.lower_rad).round(1).tolist(),
            "upper_deg": np.degrees(p.upper_rad).round(1).tolist(),
        })
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        print(f"{r['name']:8s} {r['display_name']} ({r['dof']} joints)")
        for j, lo, hi in zip(r["joints"], r["lower_deg"], r["upper_deg"], strict=True):
            print(f"    {j:14s} {lo:8.1f}° … {hi:7.1f}°")
    return 0
