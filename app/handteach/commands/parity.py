"""``handteach parity``: replay one demonstration on the sim directly and over ROS; compare.

Without ``--ros-master`` a roscore is started for the run (and stopped after it). Prints the
RMS and maximum joint difference between the two measured trajectories and whether the
gripper events match; exits 1 when the goal (RMS ≤ 1e-3 rad, same gripper events) is missed.
"""

from __future__ import annotations

import argparse
import json
import sys

GOAL_RMS_RAD = 1e-3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="px100", help="arm profile (px100, panda, …)")
    parser.add_argument("--ros-master", default=None, metavar="URI",
                        help="use this running master (default: start a roscore for the run)")
    parser.add_argument("--steps", type=int, default=8, help="poses in the demonstration (default 8)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random poses (default 0)")
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args: argparse.Namespace) -> int:
    from handteach.devices.base import DeviceError
    from handteach.robot.profile import ProfileError, load_profile
    from handteach.runs.parity import run_parity

    if args.steps < 2:
        print("handteach parity: --steps needs at least 2 poses", file=sys.stderr)
        return 2
    try:
        profile = load_profile(args.robot)
        result = run_parity(profile, master_uri=args.ros_master, steps=args.steps, seed=args.seed)
    except (ProfileError, ValueError) as exc:
        print(f"handteach parity: {exc}", file=sys.stderr)
        return 2
    except (DeviceError, RuntimeError) as exc:
        print(f"handteach parity: {exc}", file=sys.stderr)
        return 1
    ok = result.rms_rad <= GOAL_RMS_RAD and result.gripper_events_match
    if args.json:
        print(json.dumps({**result.to_json(), "goal_met": ok}))
    else:
        print(f"{profile.display_name}: {result.steps} poses, {result.samples} samples compared")
        print(f"joint difference  RMS {result.rms_rad:.2e} rad  max {result.max_rad:.2e} rad  (goal RMS ≤ 1e-3)")
        print(f"gripper events    direct {list(result.direct_gripper_events)}  ROS {list(result.ros_gripper_events)}"
              f"  ({'match' if result.gripper_events_match else 'DIFFER'})")
    return 0 if ok else 1
