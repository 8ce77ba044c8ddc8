"""``handteach report``: an HTML page with figures and plots of demonstrations."""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("demos", nargs="*", metavar="NAME|FILE",
                        help="library names or .mcap files (default: the whole library)")
    parser.add_argument("--out", type=Path, required=True, metavar="FILE", help="the HTML file to write")
    parser.add_argument("--force", action="store_true", help="replace an existing report file")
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
    if out.exists() and not args.force:
        print(f"error: {out} exists; not replaced (--force replaces it)")
        return 2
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
            figures.append(compute_figures(Path(name).stem, demo, models[robot], scene))
        except (DemoFileError, ValueError, FileNotFoundError) as exc:
            unreadable.append(Unreadable(Path(name).stem, str(exc)))
            print(f"warning: {name}: left out ({exc})")
    if not figures:
        print("error: none of the demonstrations could be read; no report written")
        return 2
    page = build_report(figures, unreadable)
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
        return 2
    if args.json:
        print(json.dumps([f.to_json() for f in figures], indent=2))
    print(f"wrote {out}: {len(figures)} demonstration(s)" + (f", {len(unreadable)} left out" if unreadable else ""))
    return 0
