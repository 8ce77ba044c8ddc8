"""``handteach validate``: Seed B's pick-and-place validation in simulation (Table 2)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="px100", help="arm profile (default px100)")
    parser.add_argument("--cycles", type=int, default=50, help="replay cycles (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the placement noise")
    parser.add_argument("--placement-noise", type=float, default=0.0, metavar="M",
                        help="jitter the cube's start by up to M metres, at most 0.06 (default 0)")
    parser.add_argument("--yaw-noise", type=float, default=0.0, metavar="DEG",
                        help="turn the cube (and its platform) by up to ± DEG degrees, at most 180 (default 0)")
    parser.add_argument("--move-target", action="store_true",
                        help="shift the destination by up to --placement-noise as well")
    parser.add_argument("--adapt", action="store_true",
                        help="replay adapted to where the cube and the destination are (default: as recorded)")
    parser.add_argument("--object-poses", choices=("sim", "camera"), default="sim",
                        help="--adapt: where the objects' poses come from: sim (default: the simulator's bodies) "
                             "or camera (the scene's workspace camera, calibrated from board views, finding the "
                             "objects by their markers; a cube it cannot see is a refused cycle)")
    parser.add_argument("--timing", choices=("fixed", "recorded"), default="fixed",
                        help="fixed (default): Seed B's --step-time per waypoint; recorded: the recorded pace")
    parser.add_argument("--step-time", type=float, default=0.6, metavar="S", help="replay moving time per step")
    parser.add_argument("--waypoint-spacing", type=float, default=0.1, metavar="RAD",
                        help="replay waypoints at least this far apart (default 0.1 rad)")
    parser.add_argument("--keep-demo", type=Path, default=None, metavar="DIR",
                        help="save the taught demonstration in DIR (default: a temporary folder)")
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args: argparse.Namespace) -> int:
    from handteach.robot.profile import ProfileError
    from handteach.runs.validation import MAX_PLACEMENT_NOISE_M, ValidationConfig, run_validation
    from handteach.teach.playback import PlaybackOptions

    if args.cycles < 1:
        print(f"handteach validate: --cycles needs at least 1, not {args.cycles}", file=sys.stderr)
        return 2
    if not 0 <= args.placement_noise <= MAX_PLACEMENT_NOISE_M:
        print(f"handteach validate: --placement-noise is 0 … {MAX_PLACEMENT_NOISE_M:g} m, "
              f"not {args.placement_noise:g}", file=sys.stderr)
        return 2
    if not 0 <= args.yaw_noise <= 180:
        print(f"handteach validate: --yaw-noise is 0 … 180 degrees, not {args.yaw_noise:g}", file=sys.stderr)
        return 2
    try:
        options = PlaybackOptions(step_time_s=args.step_time, timing=args.timing,
                                  waypoint_spacing_rad=args.waypoint_spacing if args.timing == "fixed" else None)
    except ValueError as exc:
        print(f"handteach validate: {exc}", file=sys.stderr)
        return 2
    if args.keep_demo is not None:
        from handteach.paths import UnwritableFolderError, check_writable_folder

        try:
            check_writable_folder(args.keep_demo, create=True)
        except UnwritableFolderError as exc:
            print(f"handteach validate: --keep-demo: {exc}", file=sys.stderr)
            return 2
    config = ValidationConfig(robot=args.robot, cycles=args.cycles, seed=args.seed,
                              placement_noise_m=args.placement_noise, playback=options, demo_dir=args.keep_demo,
                              yaw_noise_deg=args.yaw_noise, move_target=args.move_target, adapt=args.adapt,
                              object_poses=args.object_poses)
    try:
        result = run_validation(config)
    except (ValueError, ProfileError) as exc:
        print(f"handteach validate: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        # the teaching did not give a demonstration that can be replayed: no cycle ran. Failed
        # cycles are no error: they are counted in the result, which is printed below
        print(f"handteach validate: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(result.table())
    return 0
