"""``handteach play FILE``: check, then replay a demonstration on an arm (headless).

Every replay is preceded by a preflight against the arm and scene connected now; a failed
preflight refuses with the first offending step. ``--preflight-only`` checks and exits.
On a real arm the first replay of a recording is rehearsed in the simulator first.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from dataclasses import replace
from typing import Any

from handteach.commands.device_options import (
    add_device_arguments,
    add_workspace_camera_argument,
    device_options,
    ros_camera_options,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="a demonstration: a library name or an .mcap path")
    parser.add_argument("--robot", default=None, help="arm profile (default: the one it was recorded for)")
    add_device_arguments(parser)
    add_workspace_camera_argument(parser)
    parser.add_argument("--scene", default=None, help="the scene connected now (default: the arm's default scene)")
    parser.add_argument("--realtime", action="store_true", help="sim: run at wall-clock pace")
    parser.add_argument("--loop", type=int, default=1, metavar="N", help="play N cycles (default 1)")
    parser.add_argument("--approach-time", type=float, default=3.0, metavar="S",
                        help="moving time to the first pose, 2-10 s (default 3)")
    parser.add_argument("--timing", choices=("fixed", "recorded"), default="recorded",
                        help="recorded (default): at the pace it was recorded; fixed: every step takes --step-time")
    parser.add_argument("--step-time", type=float, default=0.6, metavar="S",
                        help="--timing fixed: moving time per step (0.6, Seed B's)")
    parser.add_argument("--waypoint-spacing", type=float, default=None, metavar="RAD",
                        help="merge steps closer than this (default: play every step)")
    parser.add_argument("--speed", type=float, default=100.0, metavar="PCT",
                        help="replay speed, 10-100 %% of the step/recorded pace (default 100)")
    parser.add_argument("--clearance", type=float, default=0.02, metavar="M",
                        help="preflight: clearance δ every link keeps from obstacles (default 0.02 m)")
    parser.add_argument("--drift-joint", type=float, default=0.15, metavar="RAD",
                        help="stop and hold when a joint drifts this far from the plan (default 0.15)")
    parser.add_argument("--drift-ee", type=float, default=0.03, metavar="M",
                        help="stop and hold when the end effector drifts this far from the plan (default 0.03)")
    parser.add_argument("--adapt", action="store_true",
                        help="replay adapted to where the cube and the destination are now (the simulator's "
                             "poses, or the arm's object pose topics); refused when a pose is missing or old")
    parser.add_argument("--max-pose-age", type=float, default=1.0, metavar="S",
                        help="--adapt: use object poses at most S seconds old (default 1)")
    parser.add_argument("--preflight-only", action="store_true", help="check the demonstration and exit")
    parser.add_argument("--untrimmed", action="store_true", help="play the whole recording, ignoring its trim")
    parser.add_argument("--rehearse", action="store_true", help="rehearse in the simulator first, on any arm")
    parser.add_argument("--skip-rehearsal", action="store_true",
                        help="real arm: do not rehearse the first replay in the simulator")
    parser.add_argument("--json", action="store_true", help="print JSON")


def _error(message: str, as_json: bool) -> int:
    if as_json:
        print(json.dumps({"ok": False, "error": message}))
    else:
        print(f"handteach play: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from handteach.devices import DeviceError, make_device
    from handteach.devices.cameras import CameraError, parse_camera_specs
    from handteach.robot.profile import ProfileError, load_profile
    from handteach.robot.scene import load_scene
    from handteach.teach.demonstration import DemonstrationError
    from handteach.teach.playback import PlaybackOptions, Player, is_real_arm, rehearse, waypoint_indices
    from handteach.teach.preflight import PreflightOptions, preflight
    from handteach.teach.store import DemoFileError, DemoLibrary
    from handteach.teach.workspace_cameras import WorkspaceCameras

    try:
        camera_specs = parse_camera_specs(args.workspace_camera)
    except ValueError as exc:
        return _error(str(exc), args.json)
    library = DemoLibrary()
    try:
        demo, review = library.load_reviewed(args.file)
        if args.untrimmed:
            demo = library.load(args.file)
    except (DemoFileError, DemonstrationError) as exc:
        return _error(str(exc), args.json)
    if args.loop < 1:
        return _error(f"--loop needs at least 1 cycle, not {args.loop}", args.json)
    try:
        options = PlaybackOptions(approach_time_s=args.approach_time, step_time_s=args.step_time,
                                  timing=args.timing, waypoint_spacing_rad=args.waypoint_spacing,
                                  speed_scale=args.speed / 100.0, drift_joint_rad=args.drift_joint,
                                  drift_ee_m=args.drift_ee, clearance_m=args.clearance,
                                  preflight=False,   # checked here, before the rehearsal too
                                  rehearse_on_real_arm=False)   # rehearsed here, logged beside the file
        checks = PreflightOptions(clearance_m=args.clearance, approach_time_s=args.approach_time,
                                  approach_speed_rad_s=options.approach_speed_rad_s)
        # the arm connected now, not necessarily the one of the recording
        profile = load_profile(args.robot or demo.info.robot)
        scene = load_scene(args.scene or profile.default_scene)
        extra: dict[str, Any] = device_options(args, args.realtime)
        if args.device == "sim":
            extra["scene"] = scene
        device = make_device(args.device, profile, **extra)
    except (ValueError, ProfileError, FileNotFoundError) as exc:
        return _error(str(exc), args.json)
    wall_start = time.perf_counter()
    try:
        device.connect()
    except DeviceError as exc:
        _error(f"cannot connect the arm: {exc}", args.json)
        return 1
    try:
        # the cameras watch the replay (what they see is reported, not stored: a replay is no recording)
        cameras = WorkspaceCameras.from_specs(camera_specs, device=device, ros_options=ros_camera_options(args))
        cameras.start()
    except CameraError as exc:
        device.disconnect()
        return _error(str(exc), args.json)
    try:
        adapted_text = None
        if args.adapt:
            try:
                demo, scene, adapted_text = _adapted(demo, profile, scene, device, args.max_pose_age)
            except ValueError as exc:     # no pose, an old one, out of reach: nothing moved
                _log(library, args.file, {"kind": "replay", "robot": profile.name, "device": args.device,
                                          "ok": False, "failed": f"not adapted: {exc}"})
                return _finish(args, {"file": args.file, "ok": False, "adapted": None, "failed": str(exc)})
            options = replace(options, restore_objects=False)
        measured = device.state().q_rad
        report = preflight(demo, profile, scene, measured, checks)
        if args.preflight_only or not report.ok:
            out = {"file": args.file, "robot": profile.name, "scene": scene.name, **report.to_json()}
            if args.json:
                print(json.dumps(out, indent=2))
            elif report.ok:
                print(f"preflight ok: {len(demo.steps)} steps on {profile.name} in '{scene.name}', "
                      f"nearest obstacle {report.min_clearance_m * 1000:.1f} mm")
            else:
                print(f"preflight refused {args.file}: {len(report.problems)} problem(s)")
                for problem in report.problems:
                    print(f"  {problem.message()}")
            return 0 if report.ok else 1
        rehearsed = None
        needs = args.rehearse or (is_real_arm(device) and not args.skip_rehearsal and not any(
            r.get("kind") == "rehearsal" and r.get("ok") and r.get("robot") == profile.name for r in review.replays))
        if needs:
            rehearsal = rehearse(demo, device, scene, options)
            rehearsed = rehearsal.result.ok
            _log(library, args.file, {"kind": "rehearsal", "robot": profile.name, "ok": rehearsal.ok,
                                      "failed": rehearsal.result.failed})
            if not rehearsal.ok:
                return _finish(args, {"file": args.file, "ok": False, "rehearsed": False,
                                      "failed": f"the rehearsal in the simulator failed: {rehearsal.result.failed}"})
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
        finally:
            watching.set()
        lost = device.state().error
        if lost and not result.ok:
            print(f"handteach play: {lost}", file=sys.stderr)
            return 1
        elapsed_device_s = device.state().time_s - t0
        final_q = device.state().q_rad
    finally:
        cameras.stop()
        device.disconnect()
    _log(library, args.file, {"kind": "replay", "robot": profile.name, "device": args.device, "ok": result.ok,
                              "failed": result.failed,
                              "drift": result.drift.to_json() if result.drift else None})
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
        "drift": result.drift.to_json() if result.drift else None,
        "rehearsed": rehearsed,
        "speed_pct": args.speed,
        "max_step_error_rad": result.max_step_error_rad,
        "max_joint_drift_rad": result.max_joint_drift_rad,
        "max_ee_drift_m": result.max_ee_drift_m,
        "device_time_s": elapsed_device_s,
        "wall_s": time.perf_counter() - wall_start,
        "final_q_rad": [float(v) for v in final_q],
        "recovered": demo.recovered,
        "trim_s": list(review.trim_s) if review.trim_s and not args.untrimmed else None,
        # grasp modes: as recorded, and as each played cycle went through them
        "adapted": adapted_text,
        "mode_sequence": demo.mode_sequence(),
        "mode_sequences_played": result.mode_sequences,
    }
    if cameras:
        out["cameras"] = cameras.summary()
    if not args.json:
        status = "ok" if result.ok else f"failed: {result.failed}"
        print(f"played {out['steps_played']} of {out['steps']} steps x {result.cycles_done}/{args.loop} cycles "
              f"on {args.device} at {args.speed:.0f} % ({status})")
        print(f"worst pose error at a step's end {result.max_step_error_rad:.4f} rad; "
              f"{elapsed_device_s:.1f} s arm time in {out['wall_s']:.1f} s")
        if out["mode_sequence"]:
            alike = sum(1 for played in result.mode_sequences if played == out["mode_sequence"])
            print(f"grasp modes {' → '.join(out['mode_sequence'])}: played through in {alike} cycle(s)")
        return 0 if result.ok else 1
    return _finish(args, out)


def _adapted(demo: Any, profile: Any, scene: Any, device: Any, max_pose_age_s: float) -> tuple[Any, Any, str]:
    """The demonstration adapted to where the arm's pose source sees the objects now, the scene as it
    stands now, and what moved; ValueError naming what is missing or out of reach."""
    from handteach.devices.sim_object_poses import object_pose_source
    from handteach.teach.adapt import adapt_to_source

    source = object_pose_source(device, scene)
    if source is None:
        raise ValueError(f"{device.name} gives no object poses (a simulator, or a ROS arm with object pose "
                         "topics in its profile): --adapt cannot know where the parts are")
    # a source just subscribed (ROS topics) gets as long as a pose may be old to hear from each object
    adapted, scene_now = adapt_to_source(demo, profile, scene, source, max_pose_age_s, wait_s=max_pose_age_s)
    return adapted.demo, scene_now, adapted.describe()


def _finish(args: argparse.Namespace, out: dict[str, Any]) -> int:
    if args.json:
        print(json.dumps(out, indent=2))
    elif not out["ok"]:
        print(f"handteach play: {out['failed']}", file=sys.stderr)
    return 0 if out["ok"] else 1


def _log(library: Any, name: str, record: dict[str, Any]) -> None:
    """Keep the outcome beside the recording; a file outside a writable folder just is not logged."""
    from handteach.teach.store import DemoFileError

    try:
        library.record_replay(name, record)
    except (DemoFileError, OSError):
        pass
