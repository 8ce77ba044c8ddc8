"""``handteach play FILE``: replay a demonstration on an arm (headless)."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

from handteach.commands.device_options import add_device_arguments, device_options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="a demonstration: a library name or an .mcap path")
    parser.add_argument("--robot", default=None, help="arm profile (default: the one it was recorded for)")
    add_device_arguments(parser)
    parser.add_argument("--realtime", action="store_true", help="sim: run at wall-clock pace")
    parser.add_argument("--loop", type=int, default=1, metavar="N", help="play N cycles (default 1)")
    parser.add_argument("--approach-time", type=float, default=3.0, metavar="S",
                        help="moving time to the first pose, 2-10 s (default 3)")
    parser.add_argument("--step-time", type=float, default=0.6, metavar="S", help="moving time per step (0.6)")
    parser.add_argument("--timing", choices=("fixed", "recorded"), default="fixed",
                        help="fixed: every step takes --step-time; recorded: the recorded timing")
    parser.add_argument("--waypoint-spacing", type=float, default=None, metavar="RAD",
                        help="merge steps closer than this (default: play every step)")
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args: argparse.Namespace) -> int:
    from handteach.devices import DeviceError, make_device
    from handteach.robot.profile import ProfileError, load_profile
    from handteach.teach.playback import PlaybackOptions, Player, waypoint_indices
    from handteach.teach.store import DemoFileError, DemoLibrary

    try:
        demo = DemoLibrary().load(args.file)
    except DemoFileError as exc:
        print(f"handteach play: {exc}", file=sys.stderr)
        return 2
    if args.loop < 1:
        print(f"handteach play: --loop needs at least 1 cycle, not {args.loop}", file=sys.stderr)
        return 2
    try:
        options = PlaybackOptions(approach_time_s=args.approach_time, step_time_s=args.step_time,
                                  timing=args.timing, waypoint_spacing_rad=args.waypoint_spacing)
        profile = load_profile(args.robot or demo.info.robot)
        device = make_device(args.device, profile, **device_options(args, args.realtime))
    except (ValueError, ProfileError) as exc:
        print(f"handteach play: {exc}", file=sys.stderr)
        return 2
    wall_start = time.perf_counter()
    try:
        device.connect()
    except DeviceError as exc:
        print(f"handteach play: cannot connect the arm: {exc}", file=sys.stderr)
        return 1
    try:
        t0 = device.state().time_s
        player = Player(device, options)
        watching = threading.Event()

        def stop_when_lost() -> None:
            # a lost arm (the ROS master gone) ends the replay at once, not at the next step
            while not watching.wait(0.05):
                if device.state().error:
                    player.stop()
                    return

        watcher = threading.Thread(target=stop_when_lost, name="play-watch", daemon=True)
        watcher.start()
        try:
            result = player.play(demo, cycles=args.loop)
        except KeyboardInterrupt:
            player.stop()
            raise
        except DeviceError as exc:   # the arm went away mid-replay (a lost ROS master, …)
            print(f"handteach play: {exc}", file=sys.stderr)
            return 1
        finally:
            watching.set()
        lost = device.state().error
        if lost and not result.ok:
            print(f"handteach play: {lost}", file=sys.stderr)
            return 1
        elapsed_device_s = device.state().time_s - t0
        final_q = device.state().q_rad
    finally:
        device.disconnect()
    out = {
        "file": args.file,
        "robot": profile.name,
        "device": args.device,
        "steps": len(demo.steps),
        "steps_played": len(waypoint_indices(demo, options.waypoint_spacing_rad)),
        "cycles_requested": args.loop,
        "cycles_done": result.cycles_done,
        "ok": result.ok,
        "failed": result.failed,
        "max_step_error_rad": result.max_step_error_rad,
        "device_time_s": elapsed_device_s,
        "wall_s": time.perf_counter() - wall_start,
        "final_q_rad": [float(v) for v in final_q],
        "recovered": demo.recovered,
        # grasp modes: as recorded, and as each played cycle went through them
        "mode_sequence": demo.mode_sequence(),
        "mode_sequences_played": result.mode_sequences,
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        status = "ok" if result.ok else f"failed: {result.failed}"
        print(f"played {out['steps_played']} of {out['steps']} steps x {result.cycles_done}/{args.loop} cycles "
              f"on {args.device} ({status})")
        print(f"worst pose error at a step's end {result.max_step_error_rad:.4f} rad; "
              f"{elapsed_device_s:.1f} s arm time in {out['wall_s']:.1f} s")
        if out["mode_sequence"]:
            alike = sum(1 for played in result.mode_sequences if played == out["mode_sequence"])
            print(f"grasp modes {' → '.join(out['mode_sequence'])}: played through in {alike} cycle(s)")
    return 0 if result.ok else 1
