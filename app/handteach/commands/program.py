"""``handteach program check FILE`` and ``handteach program run FILE``: programs of demonstrations
chosen by gestures (the format: :mod:`handteach.teach.program`).

``check`` lists every problem with its line (exit 1), or says the program can run (exit 0).
``run`` checks it, connects the arm, watches the hand in ``--source`` for gestures and runs it;
live control is off for the whole run (this command has none), Ctrl-C stops the program and
the arm holds. With ``--source demo`` the demo hand makes the gestures of ``--demo-gestures`` in
turn, one each time the program starts waiting (for tests and demonstrations).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from pathlib import Path
from typing import Any

from handteach.commands.device_options import add_device_arguments, device_options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    check = sub.add_parser("check", help="list a program's problems by line")
    check.add_argument("file", type=Path, help="a program file (.toml)")
    check.add_argument("--dir", type=Path, default=None,
                       help="demonstration library folder (default: the user's data folder)")
    check.add_argument("--json", action="store_true", help="print JSON")
    run = sub.add_parser("run", help="run a program on an arm")
    run.add_argument("file", type=Path, help="a program file (.toml)")
    run.add_argument("--dir", type=Path, default=None,
                     help="demonstration library folder (default: the user's data folder)")
    run.add_argument("--robot", default="px100", help="arm profile (default px100)")
    add_device_arguments(run)
    run.add_argument("--scene", default=None, help="the scene connected now (default: the arm's default scene)")
    run.add_argument("--realtime", action="store_true", help="sim: run at wall-clock pace")
    run.add_argument("--source", default="demo",
                     help="where the gestures come from: demo (default), webcam:N, vr[:PORT], a video file")
    run.add_argument("--demo-gestures", default=None, metavar="G,G,…",
                     help="--source demo: the gestures the demo hand makes, one each time the program waits")
    run.add_argument("--speed", type=float, default=100.0, metavar="PCT",
                     help="replay speed, 10-100 %% of the recorded pace (default 100)")
    run.add_argument("--log", type=Path, default=None,
                     help="append the run's log here (default: <program>.runs.jsonl beside the file)")
    run.add_argument("--json", action="store_true", help="print the run's log as JSON")


def _problems_out(path: Path, problems: list[Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps({"file": str(path), "ok": not problems, "problems": [p.to_json() for p in problems]},
                         indent=2))
    elif problems:
        print(f"{path.name}: {len(problems)} problem(s)")
        for problem in problems:
            print(f"  {path.name}:{problem}")


def run(args: argparse.Namespace) -> int:
    if args.action == "check":
        return _check(args)
    return _run(args)


def _read(path: Path, as_json: bool) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        if as_json:
            print(json.dumps({"file": str(path), "ok": False, "error": str(exc)}))
        else:
            print(f"handteach program: cannot read {path}: {exc}", file=sys.stderr)
        return None


def _library_folder_ok(args: argparse.Namespace) -> bool:
    """A library folder the user named must be there (the default one is made by the first
    recording): a program's demonstrations cannot be looked up in a folder that is not."""
    if args.dir is None or args.dir.is_dir():
        return True
    message = f"library folder {args.dir} {'is not a folder' if args.dir.exists() else 'does not exist'}"
    if args.json:
        print(json.dumps({"file": str(args.file), "ok": False, "error": message}))
    else:
        print(f"handteach program: {message}", file=sys.stderr)
    return False


def _parse(args: argparse.Namespace) -> tuple[Any, list[Any], Any] | None:
    """(program or None, problems, library) of FILE against its library; None (said why) when the
    library folder or the file cannot be read."""
    from handteach.teach.program import parse_program
    from handteach.teach.store import DemoLibrary

    if not _library_folder_ok(args):
        return None
    text = _read(args.file, args.json)
    if text is None:
        return None
    library = DemoLibrary(args.dir)
    program, problems = parse_program(text, library.names(), name=args.file.stem, path=args.file)
    return program, list(problems), library


def _check(args: argparse.Namespace) -> int:
    from handteach.teach.program import walk

    parsed = _parse(args)
    if parsed is None:
        return 2
    program, problems, library = parsed
    _problems_out(args.file, problems, args.json)
    if program is not None and not args.json:
        plays = program.plays()
        print(f"{args.file.name}: ok, '{program.name}': {sum(1 for _ in walk(program.steps))} steps, "
              f"{len(plays)} replay(s) of {', '.join(sorted({p.name for p in plays})) or 'nothing'}"
              f"{' (adapted)' if program.adapt and plays else ''}")
    return 0 if program is not None else 1


def _run(args: argparse.Namespace) -> int:
    from handteach.devices import DeviceError, make_device
    from handteach.robot.profile import ProfileError, load_profile
    from handteach.robot.scene import load_scene
    from handteach.teach.playback import PlaybackOptions
    from handteach.teach.program import ProgramEvent, ProgramRunner, RunnerOptions
    from handteach.tracking.gesture_act import DemoGestureDirector, GestureFeed, parse_gesture_list
    from handteach.tracking.sources import SourceError, open_source

    parsed = _parse(args)
    if parsed is None:
        return 2
    program, problems, library = parsed
    if program is None:
        _problems_out(args.file, problems, args.json)
        return 1

    def error(message: str) -> int:
        if args.json:
            print(json.dumps({"file": str(args.file), "ok": False, "error": message}))
        else:
            print(f"handteach program: {message}", file=sys.stderr)
        return 2

    gestures: list[str] | None = None
    if args.demo_gestures is not None:
        if args.source != "demo":
            return error("--demo-gestures is for --source demo")
        try:
            gestures = parse_gesture_list(args.demo_gestures)
        except ValueError as exc:
            return error(str(exc))
    try:
        options = RunnerOptions(playback=PlaybackOptions(speed_scale=args.speed / 100.0))
        profile = load_profile(args.robot)
        scene = load_scene(args.scene or profile.default_scene)
        extra: dict[str, Any] = device_options(args, args.realtime)
        if args.device == "sim":
            extra["scene"] = scene
        device = make_device(args.device, profile, **extra)
    except (ValueError, ProfileError, FileNotFoundError) as exc:
        return error(str(exc))
    try:
        source = open_source(args.source, paced=True)
    except SourceError as exc:
        return error(str(exc))
    director = DemoGestureDirector(source, gestures) if gestures is not None else None
    try:
        device.connect()
    except DeviceError as exc:
        source.close()
        error(f"cannot connect the arm: {exc}")
        return 1

    def on_event(event: ProgramEvent) -> None:
        if event.kind == "waiting" and director is not None:
            director.show_next()
        if not args.json:
            _say(event)

    runner = ProgramRunner(program, device, library, options, scene=scene, on_event=on_event,
                           log_path=args.log)
    feed = GestureFeed(source, runner.post_gesture)
    watching = threading.Event()

    def stop_when_lost() -> None:
        # a lost arm (the ROS master gone) ends the program at once
        while not watching.wait(0.05):
            if device.state().error:
                runner.stop()
                return

    watcher = threading.Thread(target=stop_when_lost, name="program-watch", daemon=True)
    try:
        feed.start()
        watcher.start()
        try:
            record = runner.run()
        except KeyboardInterrupt:
            runner.stop()
            raise
    finally:
        watching.set()
        feed.stop()
        source.close()
        device.disconnect()
    out = record.to_json()
    out["gestures_seen"] = [{"gesture": e.name, "time_s": round(e.time_s, 3)} for e in feed.fired
                            if e.name in _program_gestures()]
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        chosen = ", ".join(f"line {b['line']}: {b['chose']}" for b in record.branches) or "none"
        print(f"program '{program.name}' {record.outcome} in {record.wall_s:.1f} s; branches {chosen}; "
              f"{len(record.ignored_gestures)} gesture(s) ignored while the arm moved")
        if record.error:
            print(f"  line {record.error_line}: {record.error}")
    return 0 if record.ok else 1


def _program_gestures() -> tuple[str, ...]:
    from handteach.hand.gestures import PROGRAM_GESTURES

    return PROGRAM_GESTURES


def _say(event: Any) -> None:
    if event.kind == "step":
        print(f"  line {event.line}: {event.text}", flush=True)
    elif event.kind == "waiting":
        limit = f" (at most {event.timeout_s:g} s)" if event.timeout_s is not None else ""
        print(f"    waiting for {' or '.join(event.gestures)}{limit}", flush=True)
    elif event.kind in ("branch", "gesture", "ignored", "replay"):
        print(f"    {event.kind}: {event.text}", flush=True)
