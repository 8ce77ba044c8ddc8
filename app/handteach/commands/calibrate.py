"""``handteach calibrate``: the calibration wizard's capture sequence and fit, without a window.

The source's hand is held still at each prompted place (the demo hand goes there by itself),
the fit is printed (residuals per point in px and mm, the joint ranges, the camera →
workspace transform) and saved as a named profile the GUI and ``record`` can use.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import threading
import time
from typing import Any

NAME = "handteach calibrate"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", default="demo",
                        help="demo (default: the demo hand acts the prompts out), webcam:N, or a video file")
    parser.add_argument("--robot", default="px100", help="arm profile to calibrate for (default px100)")
    parser.add_argument("--save", default=None, metavar="NAME",
                        help="profile name (default calibration-DATE-TIME); saved in the data folder")
    parser.add_argument("--hold", type=float, default=1.0, metavar="S",
                        help="seconds the hand must hold still for a capture (default 1)")
    parser.add_argument("--timeout", type=float, default=120.0, metavar="S",
                        help="give up after S seconds without all points (default 120)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _fail(message: str, code: int = 2) -> int:
    print(f"{NAME}: {message}", file=sys.stderr)
    return code


def run(args: argparse.Namespace) -> int:
    from handteach.mapping.calibration import (
        CalibrationError,
        CalibrationProfile,
        calibrations_dir,
        check_profile_name,
        fit_calibration,
        save_profile,
    )
    from handteach.mapping.calibration_capture import CaptureSequence, fit_report
    from handteach.paths import UnwritableFolderError, check_writable_folder
    from handteach.robot.profile import ProfileError, load_profile
    from handteach.tracking.sources import DemoSource, SourceError, open_source

    # everything that can be refused is refused before a camera opens
    name = args.save or "calibration-" + dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    try:
        name = check_profile_name(name)
    except CalibrationError as exc:
        return _fail(f"--save: {exc}")
    if not (args.hold > 0 and args.timeout > 0):
        return _fail(f"--hold and --timeout must be positive (got {args.hold:g} and {args.timeout:g})")
    try:
        profile = load_profile(args.robot)
        sequence = CaptureSequence(profile, hold_s=args.hold)
    except (ProfileError, CalibrationError) as exc:
        return _fail(str(exc))
    try:
        folder = check_writable_folder(calibrations_dir(), create=True)
    except UnwritableFolderError as exc:
        return _fail(f"cannot save calibrations: {exc}")
    if args.source != "demo" and not args.source.startswith("webcam"):
        from pathlib import Path

        from handteach.tracking.sources import IMAGE_SUFFIXES

        if Path(args.source).suffix.lower() in IMAGE_SUFFIXES:
            return _fail(f"{args.source} is a still image: a calibration needs the hand at {len(sequence.prompts)} "
                         "places (a camera, a video or demo)")
    demo = args.source == "demo"
    try:
        # files and the demo hand run on their own clock (unpaced): no waiting on the wall clock
        source = open_source(args.source, paced=False, render=False) if demo else open_source(args.source, paced=False)
    except SourceError as exc:
        return _fail(str(exc))

    progress = sys.stderr if args.json else sys.stdout
    done = threading.Event()
    lock = threading.Lock()
    last_prompted = [-1]

    def prompt_next() -> None:
        prompt = sequence.current_prompt
        if prompt is None or last_prompted[0] == sequence.index:
            return
        last_prompted[0] = sequence.index
        print(f"point {sequence.index + 1} of {len(sequence.prompts)}: hold the hand {prompt.text}",
              file=progress, flush=True)
        if isinstance(source, DemoSource):
            from handteach.tracking.demo_hand import demo_place

            center, prof, flat = demo_place(prompt, profile, source.image_size)
            source.direct(center, prof, flat=flat)

    def on_result(result: Any) -> None:
        frame = result.frame
        fps = getattr(source, "fps", None)
        # files and the demo hand: their own clock (a fast read must not shorten the hold)
        time_s = frame.index / fps if fps and not args.source.startswith("webcam") else frame.capture_time_s
        with lock:
            if done.is_set():
                return
            if isinstance(source, DemoSource) and frame.index < source.directed_from_index:
                return    # a frame from before the hand was sent to this prompt, still on its way
            event = sequence.feed(result.observation, time_s)
            if event.refused:
                print(f"  {event.refused}", file=progress, flush=True)
            if event.point is not None:
                print(f"  captured: centre ({event.point.center_px[0]:.0f}, {event.point.center_px[1]:.0f}) px, "
                      f"prof {event.point.prof_px:.0f} px", file=progress, flush=True)
            if sequence.complete:
                done.set()
            else:
                prompt_next()

    from handteach.tracking.mediapipe_tracker import TrackerThread

    prompt_next()
    tracker = TrackerThread(source, on_result=on_result, lossless=not args.source.startswith("webcam"))
    started = time.monotonic()
    tracker.start()
    try:
        while not done.wait(0.05):
            if tracker.finished.is_set() or time.monotonic() - started > args.timeout:
                break
    except KeyboardInterrupt:
        tracker.stop()
        return _fail(f"interrupted after {sequence.index} of {len(sequence.prompts)} points; nothing saved", 130)
    finally:
        done.set()
        tracker.stop()
    if not sequence.complete:
        why = tracker.error or ("the source ended" if tracker.finished.is_set() else f"{args.timeout:g} s passed")
        return _fail(f"{why} with {sequence.index} of {len(sequence.prompts)} points captured; nothing saved", 1)

    try:
        result = fit_calibration(sequence.points, profile)
    except CalibrationError as exc:
        return _fail(f"the fit was refused: {exc}; nothing saved", 1)
    report = fit_report(sequence.points, result, profile, sequence.model)
    saved = CalibrationProfile.from_result(name, profile.name, args.source, result, sequence.points)
    try:
        path = save_profile(saved, folder)
    except OSError as exc:
        return _fail(f"cannot save calibration '{name}': {exc}", 1)
    report["profile"] = {"name": name, "path": str(path)}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print_report(report)
    return 0


def _print_report(report: dict[str, Any]) -> None:
    print(f"calibration for {report['robot']} ({report['image_size'][0]}x{report['image_size'][1]} px)")
    print(f"{'point':>5}  {'residual px':>11}  {'residual mm':>11}  {'RMS rad':>8}  prompt")
    for p in report["points"]:
        print(f"{p['index']:>5}  {p['residual_px']:>11.2f}  {p['residual_mm']:>11.2f}  {p['residual_rad']:>8.4f}  "
              f"{p['prompt']}")
    print(f"worst: {report['residual_px_max']:.2f} px, {report['residual_mm_max']:.2f} mm; "
          f"joint RMS {report['joint_rms_rad']:.4f} rad")
    print("joint ranges (hand px → joint rad):")
    for joint, r in report["joint_ranges"].items():
        print(f"  {joint:<14} {r['hand_feature']:<9} {r['hand_px'][0]:7.1f} … {r['hand_px'][1]:7.1f} px → "
              f"{r['joint_rad'][0]:+.3f} … {r['joint_rad'][1]:+.3f} rad")
    cart = report["camera_to_workspace"]
    space = report["hand_space_points"]
    if space:
        print("hand space (the wrist held where the gripper is):")
        for p in space:
            residual = "-" if p["residual_mm"] is None else f"{p['residual_mm']:.1f} mm"
            print(f"{p['index']:>5}  {residual:>11}  {p['prompt']}")
    if cart is None:
        print(f"camera → workspace: {report['camera_to_workspace_note']}")
    else:
        R = cart["R_cam_to_base"]
        print(f"camera → workspace: scale {cart['scale']:.3f}, t {[round(v, 3) for v in cart['t_base_m']]} m, "
              f"RMS {cart['rms_mm']:.1f} mm")
        for row in R:
            print("  " + " ".join(f"{v:+.3f}" for v in row))
    print(f"saved profile '{report['profile']['name']}': {report['profile']['path']}")
