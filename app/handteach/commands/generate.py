"""``handteach generate``: many demonstrations from a few, in the physics simulator.

Each new episode is a new scene (the part, and the destination with --move-target, placed at
random), a source demonstration adapted to it as the adapted replay adapts one, executed in the
simulator and kept only if the part ends up placed. The kept episodes are ordinary recordings in
--out; an interrupted run goes on with --resume.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("demos", nargs="+", metavar="NAME|FILE", help="source demonstrations (library names or files)")
    parser.add_argument("--count", type=int, required=True, metavar="N", help="episodes to keep")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the generated episodes")
    parser.add_argument("--placement-noise", type=float, default=0.06, metavar="M",
                        help="shift the part (with its support) by up to M metres, at most 0.06 (default 0.06)")
    parser.add_argument("--yaw-noise", type=float, default=45.0, metavar="DEG",
                        help="turn the part by up to ± DEG degrees (default 45)")
    parser.add_argument("--move-target", action="store_true", help="shift the destination by up to M as well")
    parser.add_argument("--seed", type=int, default=0, help="seed of the scenes (default 0)")
    parser.add_argument("--robot", default=None, help="the arm to generate on (default: the demonstrations' arm)")
    parser.add_argument("--workers", type=int, default=0, metavar="K",
                        help="simulators side by side (default: the machine's cores)")
    parser.add_argument("--choose", choices=("nearest", "random"), default="nearest",
                        help="which source each episode adapts: nearest in part pose (default), or random")
    parser.add_argument("--resume", action="store_true", help="finish an interrupted generation in --out")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run the attempts on a Ray cluster at ADDRESS (auto: a local one); --out and the "
                             "demonstrations must be on a folder every machine of it shares (needs handteach[ray])")
    parser.add_argument("--dir", type=Path, default=None,
                        help="library folder for NAME (default: the user's data folder)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")


def _bar(progress: object) -> str:
    from handteach.runs.generation.campaign import Progress

    assert isinstance(progress, Progress)
    width = 28
    filled = int(round(width * progress.kept / max(progress.requested, 1)))
    return (f"\r[{'#' * filled}{'.' * (width - filled)}] {progress.kept}/{progress.requested} kept, "
            f"{progress.attempts} tried ({100 * progress.success_rate:.0f} % success), "
            f"{progress.episodes_per_minute:.1f}/min")


def run(args: argparse.Namespace) -> int:
    from handteach.runs.generation.campaign import run_generation
    from handteach.runs.generation.plan import GenerateConfig, GenerationError
    from handteach.teach.store import DemoFileError, DemoLibrary

    if args.dir is not None and not args.dir.is_dir():
        print(f"handteach generate: library folder {args.dir} does not exist", file=sys.stderr)
        return 2
    library = DemoLibrary(args.dir)
    paths = []
    for name in args.demos:
        try:
            paths.append(library.resolve(name))
        except (DemoFileError, FileNotFoundError, ValueError) as exc:
            print(f"handteach generate: {name}: {exc}", file=sys.stderr)
            return 2
    config = GenerateConfig(count=args.count, out=args.out, placement_noise_m=args.placement_noise,
                            yaw_noise_deg=args.yaw_noise, move_target=args.move_target, seed=args.seed,
                            robot=args.robot, workers=args.workers, choice=args.choose)
    interactive = sys.stderr.isatty()

    def on_progress(progress: object) -> None:
        if interactive:
            print(_bar(progress), end="", file=sys.stderr, flush=True)

    try:
        summary = run_generation(config, paths, resume=args.resume, on_progress=on_progress, ray_address=args.ray)
    except GenerationError as exc:
        print(f"handteach generate: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\nhandteach generate: interrupted; the kept episodes are in {args.out} (--resume goes on)",
              file=sys.stderr)
        return 130
    if interactive:
        print(file=sys.stderr)
    j = summary.to_json()
    if args.json:
        print(json.dumps(j, indent=2))
    else:
        failures = ", ".join(f"{k} {v}" for k, v in j["failures"].items()) or "none"
        print(f"kept {j['kept']}/{j['requested']} episodes in {j['out']} from {j['attempts']} attempts "
              f"({100 * j['success_rate']:.1f} % success; failures: {failures})")
        print(f"{j['episodes_per_minute']:.1f} kept episodes a minute on {j['workers']} worker(s), "
              f"physics at {j['physics_realtime_factor']}x real time")
    return 0 if summary.complete else 1
