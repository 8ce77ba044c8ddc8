"""``handteach grasp-bench``: carry objects along aggressive references, GWS constraint off and on."""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=50, help="trials each way, off and on (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the references' random parts")
    parser.add_argument("--grip-force", type=float, default=10.0, metavar="N",
                        help="finger force of the light grip (default 10 N)")
    parser.add_argument("--margin", type=float, default=0.2,
                        help="GWS fraction the constrained QP keeps in reserve, 0 … 0.9 (default 0.2)")
    parser.add_argument("--progress", action="store_true", help="print a line per trial to stderr")
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args: argparse.Namespace) -> int:
    from handteach.runs.grasp_bench import GraspBenchConfig, TrialResult, run_grasp_bench

    if args.trials < 1:
        print(f"handteach grasp-bench: --trials needs at least 1, got {args.trials}", file=sys.stderr)
        return 2
    if not 0.0 <= args.margin <= 0.9:
        print(f"handteach grasp-bench: --margin is 0 … 0.9, got {args.margin}", file=sys.stderr)
        return 2
    if not 0.5 <= args.grip_force <= 70.0:
        print(f"handteach grasp-bench: --grip-force is 0.5 … 70 N (the Panda's), got {args.grip_force}",
              file=sys.stderr)
        return 2
    config = GraspBenchConfig(trials=args.trials, seed=args.seed, grip_force_n=args.grip_force,
                              grasp_margin=args.margin)

    def report(trial: TrialResult) -> None:
        print(f"trial {trial.index + 1}/{args.trials} {'on ' if trial.constrained else 'off'} "
              f"{trial.object_name} aggressiveness {trial.aggressiveness:.2f}: "
              f"{'DROPPED' if trial.dropped else 'held'}, slip {trial.slip_mm:.2f} mm, "
              f"lag {trial.lag_mm_mean:.1f} mm", file=sys.stderr, flush=True)

    result = run_grasp_bench(config, progress=report if args.progress else None)
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(result.table())
    return 0
