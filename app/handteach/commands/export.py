"""``handteach export``: demonstrations as a robot-learning data set (LeRobot v3.0)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not WIDTHxHEIGHT (e.g. 320x240)") from None
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("demos", nargs="+", metavar="NAME|FILE|DIR",
                        help="library names, .mcap files, or folders of them (a generation's --out)")
    parser.add_argument("--format", default="lerobot", choices=["lerobot"],
                        help="data set format: lerobot (LeRobotDataset v3.0)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="new folder for the data set")
    parser.add_argument("--fps", type=int, default=30, help="frame rate the recordings are resampled to (default 30)")
    parser.add_argument("--task", default=None, metavar="TEXT",
                        help="what the demonstrations do, in words (default: pick and place)")
    parser.add_argument("--camera", default="recorded", choices=["recorded", "scene", "none"],
                        help="recorded (default): the workspace cameras recorded with the demonstrations, or for a "
                             "set recorded without one a video of the arm and objects rendered from the recorded "
                             "states; scene: also render a recorded camera's view for recordings that lack it; "
                             "none: no images")
    parser.add_argument("--camera-size", type=_size, default=(320, 240), metavar="WxH",
                        help="scene camera size in pixels, both even (default 320x240)")
    parser.add_argument("--include-recovered", action="store_true",
                        help="also export recordings that ended without a proper close (what was read)")
    parser.add_argument("--include-failures", action="store_true",
                        help="also export demonstrations tagged failure (left out by default)")
    parser.add_argument("--untrimmed", action="store_true", help="export whole recordings, ignoring their trims")
    parser.add_argument("--dir", type=Path, default=None, help="library folder (default: the user's data folder)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")


def run(args: argparse.Namespace) -> int:
    from handteach.paths import free_space_text, out_of_room
    from handteach.robot.profile import ProfileError, load_profile
    from handteach.teach.demonstration import DemonstrationError
    from handteach.teach.export.lerobot import DEFAULT_TASK, ExportError, ExportOptions, LeRobotExporter, NamedDemo
    from handteach.teach.integrity import export_refusal
    from handteach.teach.store import DemoFileError, DemoLibrary

    if args.dir is not None and not args.dir.is_dir():
        print(f"error: library folder {args.dir} does not exist; nothing was written")
        return 2
    library = DemoLibrary(args.dir)
    demos = []
    left_out: list[str] = []
    names: list[str] = []
    for given in args.demos:
        if Path(given).is_dir():      # a folder of recordings (a generation's): each of them, by name
            found = sorted(str(p) for p in Path(given).glob("*.mcap"))
            if not found:
                print(f"error: {given} holds no recordings (.mcap); nothing was written")
                return 2
            names.extend(found)
        else:
            names.append(given)
    try:
        for name in names:
            # the review decides: failures stay out unless asked, trims apply (the files stay whole)
            demo, review = library.load_reviewed(name)
            if args.untrimmed:
                demo = library.load(name)
            if review.tag == "failure" and not args.include_failures:
                left_out.append(name)
                continue
            integrity = demo.integrity()
            refusal = export_refusal(integrity, args.fps)
            if refusal is not None:
                print(f"error: {name} ({integrity.rate_text()}): {refusal}; nothing was written")
                return 2
            demos.append(NamedDemo(name, demo))
    except (DemoFileError, DemonstrationError) as exc:
        print(f"error: {exc}; nothing was written")
        return 2
    if not demos:
        print(f"error: every demonstration given is tagged failure ({', '.join(left_out)}); "
              "--include-failures exports them; nothing was written")
        return 2
    robot = demos[0].demo.info.robot
    try:
        profile = load_profile(robot)
    except (ProfileError, FileNotFoundError, ValueError) as exc:
        print(f"error: {demos[0].name}: its robot '{robot}' is unknown here ({exc}); nothing was written")
        return 2
    options = ExportOptions(fps=args.fps, task=args.task if args.task is not None else DEFAULT_TASK,
                            camera=args.camera, camera_size_px=args.camera_size)

    def make_renderer(scene: str):  # type: ignore[no-untyped-def]
        from handteach.devices.sim_render import SceneRenderer

        w, h = options.camera_size_px
        return SceneRenderer(profile, scene, w, h)

    try:
        exporter = LeRobotExporter(profile, options, make_renderer)
        summary = exporter.export(demos, args.out, allow_recovered=args.include_recovered)
    except (ExportError, ValueError) as exc:
        print(f"error: {exc}; nothing was written")
        return 2
    except OSError as exc:
        folder = Path(args.out).resolve().parent
        room = out_of_room(exc)
        if room is not None:
            print(f"error: {room} while writing the data set in {folder} ({free_space_text(folder)}); "
                  "nothing was left behind: make room and export again")
        else:
            print(f"error: cannot write {args.out}: {exc.strerror or exc}; nothing was left behind")
        return 2
    result = {"out": str(summary.out_dir), "format": "LeRobotDataset v3.0", "episodes": summary.episodes,
              "frames": summary.frames, "fps": options.fps, "tasks": summary.tasks, "videos": summary.video_keys,
              "notes": summary.notes, "resampling": summary.resampling, "left_out_failures": left_out}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"wrote LeRobotDataset v3.0 to {summary.out_dir}: {summary.episodes} episode(s), "
              f"{summary.frames} frames at {options.fps} fps"
              + (f", video {', '.join(summary.video_keys)}" if summary.video_keys else ""))
        for note in summary.notes:
            print(f"note: {note}")
        if left_out:
            print(f"left out (tagged failure; --include-failures exports them): {', '.join(left_out)}")
    return 0
