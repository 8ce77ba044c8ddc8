"""``handteach report``: an HTML page with figures and plots of demonstrations."""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("demos", nargs="*", metavar="NAME|FILE|DIR",
                        help="library names or .mcap files (default: the whole library), or a generation's folder "
                             "(handteach generate --out DIR): its placements on the table, success and failures")
    parser.add_argument("--out", type=Path, required=True, metavar="FILE", help="the HTML file to write")
    parser.add_argument("--force", action="store_true", help="replace an existing report file")
    parser.add_argument("--replay", type=int, default=0, metavar="N",
                        help="replay each Seed-B demonstration N times on the simulated arm and report its "
                             "success and placement error (default 0: no replay)")
    parser.add_argument("--dir", type=Path, default=None, help="library folder (default: the user's data folder)")
    parser.add_argument("--json", action="store_true", help="also print the figures as JSON")


def run(args: argparse.Namespace) -> int:
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.teach.demo_figures import compute_figures
    from handteach.teach.report import Unreadable, build_report
    from handteach.teach.store import DemoFileError, DemoLibrary

    out: Path = args.out
    if not 0 <= args.replay <= 100:
        print(f"error: --replay {args.replay}: give 0 to 100 cycles")
        return 2
    if out.exists() and not args.force:
        print(f"error: {out} exists; not replaced (--force replaces it)")
        return 2
    from handteach.paths import UnwritableFolderError, check_writable_folder

    if args.dir is not None and not args.dir.is_dir():
        print(f"error: library folder {args.dir} does not exist")
        return 2
    try:   # the report's folder must be there and take a file, before any figure is computed
        check_writable_folder(out.parent)
    except UnwritableFolderError as exc:
        print(f"error: cannot write {out}: {exc}")
        return 2
    if len(args.demos) == 1 and Path(args.demos[0]).is_dir():
        return _generation_report(Path(args.demos[0]), out, args.json)
    library = DemoLibrary(args.dir)
    names = list(args.demos) or library.names()
    if not names:
        print(f"error: no demonstrations given and none in {library.folder}")
        return 2
    figures, unreadable = [], []
    models: dict[str, RobotModel] = {}
    for name in names:
        try:
            demo = library.load(name)
            robot = demo.info.robot
            if robot not in models:
                models[robot] = RobotModel(load_profile(robot))
            scene_name = demo.info.scene or models[robot].profile.default_scene
            try:
                scene = load_scene(scene_name)
            except (FileNotFoundError, ValueError):
                scene = None
            figures_of = compute_figures(Path(name).stem, demo, models[robot], scene)
            if args.replay and scene is not None:
                figures_of = _replayed(figures_of, demo, models[robot].profile, scene, args.replay)
            figures.append(figures_of)
        except (DemoFileError, ValueError, FileNotFoundError) as exc:
            unreadable.append(Unreadable(Path(name).stem, str(exc)))
            print(f"warning: {name}: left out ({exc})")
    if not figures:
        print("error: none of the demonstrations could be read; no report written")
        return 2
    page = build_report(figures, unreadable)
    if not _write_page(out, page):
        return 2
    if args.json:
        print(json.dumps([f.to_json() for f in figures], indent=2))
    print(f"wrote {out}: {len(figures)} demonstration(s)" + (f", {len(unreadable)} left out" if unreadable else ""))
    return 0


def _write_page(out: Path, page: str) -> bool:
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        # written beside the target and moved over it: a failed write leaves the old file whole
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", dir=out.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(page)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    except OSError as exc:
        print(f"error: cannot write {out}: {exc.strerror or exc}")
        return False
    return True


def _generation_report(folder: Path, out: Path, as_json: bool) -> int:
    """A generation folder (handteach generate --out DIR): its placements, success and failures."""
    from handteach.runs.generation.plan import GenerationError
    from handteach.runs.generation.report import build_generation_report

    try:
        page, figures = build_generation_report(folder)
    except GenerationError as exc:
        print(f"error: {exc}")
        return 2
    if not _write_page(out, page):
        return 2
    if as_json:
        print(json.dumps(figures, indent=2))
    print(f"wrote {out}: the generation in {folder} ({figures['kept']} kept of {figures['attempts']} attempts)")
    return 0


def _replayed(figures, demo, profile, scene, cycles: int):  # type: ignore[no-untyped-def]
    """The figures with the outcome of replaying the demonstration on the sim (Seed-B scenes only:
    the judge follows the cube to the target)."""
    import dataclasses

    from handteach.runs.validation import ValidationConfig, replay_and_judge

    if scene.target is None or "cube" not in {o.name for o in scene.objects}:
        return figures
    try:
        results, _ = replay_and_judge(demo, profile, scene, cycles, ValidationConfig().playback)
    except (RuntimeError, ValueError) as exc:
        print(f"warning: {figures.name}: not replayed ({exc})")
        return figures
    if not results:
        return figures
    return dataclasses.replace(
        figures, replay_cycles=len(results), replay_successes=sum(r.outcome == "success" for r in results),
        replay_error_m=sum(r.placement_error_mm for r in results) / len(results) / 1000.0)
