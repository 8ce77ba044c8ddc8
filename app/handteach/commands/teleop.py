"""``handteach teleop``: the live loop without a window — a hand moves the arm.

source → tracker thread → live control step (filter, features, Seed-B mapping, rate limit)
→ device. Reports commands sent, frames dropped and capture→command latency.
"""

from __future__ import annotations

import argparse
import json
import sys

from handteach.commands.device_options import (
    add_device_arguments,
    add_mapping_argument,
    add_workspace_camera_argument,
    choose_mapping,
    device_options,
    ros_camera_options,
)
from handteach.commands.track import add_source_arguments, announce_vr, connect_or_release, run_tracker, vr_counts


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", default="demo", help="webcam:N, a video or image path, "
                        "vr[:PORT][:lan] (a VR headset), or demo (default)")
    parser.add_argument("--robot", default="px100", help="arm profile (px100, panda, …)")
    add_mapping_argument(parser)
    add_device_arguments(parser)
    add_workspace_camera_argument(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_source_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from handteach.devices import make_device
    from handteach.devices.cameras import CameraError, parse_camera_specs
    from handteach.mapping.base import Mapping
    from handteach.mapping.seed_b import SeedBMapping
    from handteach.robot.profile import ProfileError, load_profile
    from handteach.teach.live import LiveController
    from handteach.teach.workspace_cameras import WorkspaceCameras
    from handteach.tracking.mediapipe_tracker import TrackerThread, TrackResult
    from handteach.tracking.sources import SourceError, open_source

    try:
        camera_specs = parse_camera_specs(args.workspace_camera)
    except ValueError as exc:
        print(f"handteach teleop: {exc}", file=sys.stderr)
        return 2
    try:
        profile = load_profile(args.robot)
    except (ProfileError, FileNotFoundError) as exc:
        print(f"handteach teleop: {exc}", file=sys.stderr)
        return 2
    try:
        mapping_name = choose_mapping(args.mapping, profile)
    except ValueError as exc:
        print(f"handteach teleop: {exc}", file=sys.stderr)
        return 2
    try:
        source = open_source(args.source, paced=not args.fast, size=args.size)
    except SourceError as exc:
        print(f"handteach teleop: {exc}", file=sys.stderr)
        return 2
    try:
        device = make_device(args.device, profile, **device_options(args, realtime=True))
    except (ProfileError, ValueError) as exc:
        source.close()
        print(f"handteach teleop: {exc}", file=sys.stderr)
        return 2
    if not connect_or_release(device, source, "teleop"):
        return 2
    try:
        # the cameras run beside the loop (teleop records nothing): their figures check a set-up
        cameras = WorkspaceCameras.from_specs(camera_specs, device=device, ros_options=ros_camera_options(args))
        cameras.start()
    except CameraError as exc:
        device.disconnect()
        source.close()
        print(f"handteach teleop: {exc}", file=sys.stderr)
        return 2
    announce_vr(source, "teleop")
    if mapping_name == "cartesian":
        from handteach.mapping.cartesian import CartesianMapping

        mapping: Mapping = CartesianMapping(profile, scene=getattr(device, "scene", None))
    else:
        mapping = SeedBMapping(profile=profile)
    controller = LiveController(device, mapping)

    def on_result(result: TrackResult) -> None:
        controller.step(result.observation)

    thread = TrackerThread(source, on_result=on_result, lossless=args.fast)
    try:
        # the watchdog holds the arm if frames stop coming
        elapsed = run_tracker(thread, args.duration, on_tick=controller.watchdog, tick_s=0.02)
    finally:
        controller.hold()
        final_q = device.state().q_rad
        cameras.stop()
        device.disconnect()
    s, t = controller.stats, thread.stats
    latency = {k: (round(v, 2) if v is not None else None) for k, v in s.latency_ms().items()}
    result = {
        "source": args.source, "robot": profile.name, "device": args.device, "mapping": mapping_name,
        "frames": t.tracked, "detected": t.detected, "dropped": t.dropped, "dropped_at_start": t.dropped_at_start,
        "commands": s.commands, "holds": s.holds, "inactive_frames": s.inactive,
        "rate_limited": s.rate_limited, "fps": round(t.tracked / elapsed, 2),
        "latency_ms": latency, "final_q_rad": [round(float(v), 4) for v in final_q],
    }
    vr = vr_counts(source)
    if vr is not None:
        result["vr"] = vr
    if cameras:
        result["cameras"] = cameras.summary()
    if thread.error:
        result["error"] = thread.error
    if args.json:
        print(json.dumps(result))
    else:
        print(f"source    {args.source} → {profile.display_name} ({args.device}, {mapping_name} mapping)")
        print(f"frames    {t.tracked} tracked, {t.detected} with a hand, {t.dropped} dropped")
        print(f"commands  {s.commands} sent, {s.holds} holds, {s.inactive} frames without the activation pose")
        print(f"latency   capture→command p50 {latency['p50']} ms, p99 {latency['p99']} ms")
        for name, figures in (result.get("cameras") or {}).items():
            print(f"camera    {name} ({figures['source']}): {figures['captured']} frames, {figures['gaps']} gap(s)"
                  + (f", stopped: {figures['error']}" if figures["error"] else ""))
        if thread.error:
            print(f"error     {thread.error}")
    return 1 if thread.error else 0
