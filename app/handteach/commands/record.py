"""``handteach record``: teach a demonstration without a window.

The source's frames are tracked (MediaPipe, or the demo hand's own landmarks) on worker
threads; each observation drives the live loop (the arm follows the hand) and the teach
state machine, which records every command sent while the activation pose is held. The file
is written as it goes, so an interrupted run still leaves a readable demonstration.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from handteach.commands.device_options import add_device_arguments, device_options

NAME = "handteach record"


def _refuse(message: str) -> int:
    print(f"{NAME}: {message}", file=sys.stderr)
    return 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", default="demo", help="webcam:N, a video or image path, "
                        "vr[:PORT][:lan] (a VR headset), or demo (default)")
    parser.add_argument("--robot", default="px100", help="arm profile (default px100)")
    add_device_arguments(parser)
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: when the source ends)")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help="the .mcap file to write (never overwritten; default: a new file in the library)")
    parser.add_argument("--fast", action="store_true",
                        help="do not pace video files at their frame rate (the arm then lags behind)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary at the end")


def run(args: argparse.Namespace) -> int:
    from handteach import __version__
    from handteach.devices import make_device
    from handteach.mapping.seed_b import SeedBMapping
    from handteach.paths import UnwritableFolderError, check_writable_folder
    from handteach.robot.profile import ProfileError, load_profile
    from handteach.teach.demonstration import DemoInfo
    from handteach.teach.live import LiveControlConfig, LiveController
    from handteach.teach.machine import TeachMachine
    from handteach.teach.step_probe import device_probe
    from handteach.teach.store import DemoFileError, DemoLibrary, DemoWriter, now_utc_iso
    from handteach.tracking.mediapipe_tracker import TrackerThread, TrackResult
    from handteach.tracking.sources import SourceError, open_source

    # everything that can be refused is refused before the arm or the camera is touched
    out: Path | None = args.out
    if args.duration is not None and not args.duration > 0:
        return _refuse(f"--duration must be a positive number of seconds, not {args.duration:g}")
    if out is not None:
        if out.suffix != ".mcap":
            out = out.with_suffix(out.suffix + ".mcap") if out.suffix else out.with_suffix(".mcap")
        if out.exists():
            return _refuse(f"{out} exists; a recording never overwrites another (choose a new --out)")
    try:
        check_writable_folder(out.parent if out is not None else DemoLibrary().folder, create=out is None)
    except UnwritableFolderError as exc:
        return _refuse(f"cannot write {out}: {exc}" if out is not None
                       else f"cannot write into the demonstration library: {exc}")
    try:
        profile = load_profile(args.robot)
        device = make_device(args.device, profile, **device_options(args, realtime=True))
    except (ProfileError, ValueError) as exc:
        return _refuse(str(exc))
    try:
        source = open_source(args.source, paced=not args.fast)
    except SourceError as exc:
        return _refuse(str(exc))

    mapping = SeedBMapping(profile=profile)
    library = DemoLibrary()

    def make_info() -> DemoInfo:
        return DemoInfo(profile.name, profile.arm_joints, __version__, now_utc_iso(), source=args.source,
                        mapping={"name": mapping.name, **mapping.config.to_json()}, scene=device.scene_name,
                        nominal_rate_hz=source.fps or 1.0 / LiveControlConfig().nominal_dt_s)

    def make_recorder(info: DemoInfo, on_error):  # type: ignore[no-untyped-def]
        if out is not None:
            return DemoWriter(out, info, on_error=on_error)
        return library.create_writer(info, on_error=on_error)

    teach = TeachMachine(make_info, make_recorder, probe=device_probe(device))
    from handteach.commands.track import announce_vr, connect_or_release

    if not connect_or_release(device, source, "record"):
        return 2
    announce_vr(source, "record")
    controller = LiveController(device, mapping)
    controller.add_observer(teach.on_command)
    controller.add_state_observer(teach.on_state_seen)

    def on_result(result: TrackResult) -> None:
        if result.observation is not None:
            teach.on_observation(result.observation)
        controller.step(result.observation)

    tracker = TrackerThread(source, on_result=on_result)
    started = teach.press("R")
    if not started.accepted:
        # the machine's reason is worded for the window's R key; say it as this command does
        detail = started.reason.split(": ", 1)[-1]
        device.disconnect()
        source.close()
        return _refuse(f"cannot start the recording: {detail}")
    # with --json, stdout carries only the summary; progress goes to stderr
    status_out = sys.stderr if args.json else sys.stdout
    print(f"{started.reason}", file=status_out, flush=True)
    wall_start = time.monotonic()
    tracker.start()
    try:
        next_report = wall_start + 0.5
        while True:
            if tracker.finished.wait(0.02):
                break
            controller.watchdog()
            now = time.monotonic()
            if args.duration is not None and now - wall_start >= args.duration:
                break
            if teach.state.value != "recording":
                break      # the writer stopped (disk full): live control goes on, recording ends
            if now >= next_report:
                steps, t_last = teach.recording_progress()
                # a progress line every half second: steps so far and the time of the newest step
                print(f"recording t={t_last:.3f} s steps={steps}", file=status_out, flush=True)
                next_report = now + 0.5
    except KeyboardInterrupt:
        pass
    finally:
        tracker.stop()
        controller.hold()
        message = teach.snapshot().message
        if teach.state.value == "recording":
            message = teach.press("R").reason
        device.disconnect()
    path = teach.last_path
    error = None
    if path is not None:
        teach.wait_recorder_closed(10.0)
    summary = {"file": str(path) if path else None, "message": message, "frames": tracker.stats.tracked,
               "detected": tracker.stats.detected, "commands": controller.stats.commands,
               "tracker_error": tracker.error}
    if path is not None and path.exists():
        try:
            demo = library.load(path)
            summary.update(steps=len(demo.steps), duration_s=demo.duration_s, recovered=demo.recovered)
        except DemoFileError as exc:
            error = str(exc)
            summary.update(steps=0, duration_s=0.0, error=error)
    else:
        summary.update(steps=0, duration_s=0.0)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(message)
        if tracker.error:
            print(f"source/tracker: {tracker.error}", file=sys.stderr)
        if path is not None and summary.get("steps"):
            print(f"saved {path} ({summary['steps']} steps, {summary['duration_s']:.1f} s)")
    return 0 if summary.get("steps") else 1
