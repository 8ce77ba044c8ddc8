"""``handteach record``: teach a demonstration without a window.

The source's frames are tracked (MediaPipe, or the demo hand's own landmarks) on worker
threads; each observation drives the live loop (the arm follows the hand) and the teach
state machine, which records every command sent while the activation pose is held. The file
is written as it goes, so an interrupted run still leaves a readable demonstration.

The mapping is Seed B's joint mapping for a 4-joint arm (the PX100) and the Cartesian
retargeting for the others (the Panda), as ``teleop`` chooses. With the Cartesian mapping in a
scene with objects the grasp modes run and every step stores its mode; there the demo hand
acts out the scene's pick-and-place through the Cartesian mapping, as the validation teaches it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from handteach.commands.device_options import (
    add_device_arguments,
    add_mapping_argument,
    add_workspace_camera_argument,
    choose_mapping,
    device_options,
    ros_camera_options,
)

NAME = "handteach record"
# The Cartesian pick-and-place at 3/4 of the validation's pace: about 15 s like the PX100's
# Seed-B act, its release done by 13.5 s (the validation's pace takes 20 s)
DEMO_ACT_TIME_SCALE = 0.75


def _refuse(message: str) -> int:
    print(f"{NAME}: {message}", file=sys.stderr)
    return 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", default="demo", help="webcam:N, a video or image path, "
                        "vr[:PORT][:lan] (a VR headset), or demo (default)")
    parser.add_argument("--robot", default="px100", help="arm profile (px100, panda, …; default px100)")
    add_mapping_argument(parser)
    add_device_arguments(parser)
    add_workspace_camera_argument(parser)
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: when the source ends)")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help="the .mcap file to write (never overwritten; default: a new file in the library)")
    parser.add_argument("--fast", action="store_true",
                        help="do not pace video files at their frame rate (the arm then lags behind)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary at the end")


def _has_pick_and_place(scene: Any) -> bool:
    """A scene the demo hand's Cartesian act fits: a cube to pick and a target to put it on."""
    return scene is not None and scene.target is not None and any(o.name == "cube" for o in scene.graspables)


@dataclass
class _LiveSetup:
    """The mapping a recording drives the arm with, and what comes with it."""

    mapping: Any
    mapping_json: dict[str, Any]         # kept in the recording: the mapping it was made with
    calibration: dict[str, Any]          # and, for a Cartesian one, its workspace transform
    live_config: Any                     # LiveControlConfig
    modes: Any = None                    # the grasp mode machine: Cartesian mapping in a scene with objects
    demo_act_workspace: Any = None       # set: the demo hand acts out the scene's pick-and-place with it
    failed_grasps: list[str] = field(default_factory=list)   # why grasps went back to APPROACH


def _live_setup(mapping_name: str, profile: Any, device: Any, demo_source: bool) -> _LiveSetup:
    from handteach.teach.live import LiveControlConfig

    if mapping_name == "joint":
        from handteach.mapping.seed_b import SeedBMapping

        seed_b = SeedBMapping(profile=profile)
        return _LiveSetup(seed_b, {"name": seed_b.name, **seed_b.config.to_json()}, {}, LiveControlConfig())
    from handteach.mapping.cartesian import CartesianMapping
    from handteach.mapping.workspace import WorkspaceTransform

    scene = getattr(device, "scene", None)   # the simulator's; a real arm's table is not known here
    # Seed B's act is a joint motion of the PX100: through the Cartesian mapping the demo hand acts
    # out the scene's pick-and-place instead, with the validation's motion scale and table clearance
    demo_act = demo_source and _has_pick_and_place(scene)
    workspace = None
    live_config = LiveControlConfig()
    if demo_act:
        from handteach.runs.validation import CARTESIAN_MOTION_SCALE

        workspace = WorkspaceTransform(scale=CARTESIAN_MOTION_SCALE)
        # noiseless landmarks: the filter's lag would anchor the clutch a few mm off
        live_config = LiveControlConfig(filter_landmarks=False)
    mapping = CartesianMapping(profile, scene=scene, transform=workspace)
    collision = mapping.retargeter.collision
    if demo_act and collision is not None:
        from handteach.mapping.retarget.collision_limit import TABLE
        from handteach.runs.validation import TABLE_GRIPPER_CLEARANCE_M

        # the act sets the cube down on the table: the fingers may come this close to it
        collision.set_clearance(collision.gripper_links, TABLE, TABLE_GRIPPER_CLEARANCE_M)
    transform = mapping.transform
    setup = _LiveSetup(mapping, {"name": mapping.name, "motion_scale": transform.scale},
                       {"name": "", "workspace": transform.to_dict()}, live_config,
                       demo_act_workspace=transform if demo_act else None)
    if scene is not None and scene.graspables:
        from handteach.teach.modes import Mode, ModeMachine, ModeTransition

        def on_transition(transition: ModeTransition) -> None:
            if transition.after is Mode.APPROACH and transition.before in (Mode.GRASP, Mode.TRANSPORT):
                setup.failed_grasps.append(transition.reason)

        # a simulator tells whether the fingers hold the object; a real arm cannot
        sensor = device if hasattr(device, "finger_contacts") and hasattr(device, "object_pose") else None
        setup.modes = ModeMachine(mapping.robot, scene, mapping.retargeter, sensor, on_transition=on_transition)
    return setup


def run(args: argparse.Namespace) -> int:
    from handteach import __version__
    from handteach.devices import make_device
    from handteach.devices.cameras import CameraError, parse_camera_specs
    from handteach.paths import UnwritableFolderError, check_writable_folder
    from handteach.robot.profile import ProfileError, load_profile
    from handteach.teach.demonstration import DemoInfo
    from handteach.teach.live import CommandEvent, LiveControlConfig, LiveController
    from handteach.teach.machine import TeachMachine
    from handteach.teach.step_probe import device_probe
    from handteach.teach.store import DemoFileError, DemoLibrary, DemoWriter, now_utc_iso
    from handteach.teach.workspace_cameras import WorkspaceCameras
    from handteach.tracking.mediapipe_tracker import TrackerThread, TrackResult
    from handteach.tracking.sources import SourceError, open_source

    # everything that can be refused is refused before the arm or the camera is touched
    out: Path | None = args.out
    if args.duration is not None and not args.duration > 0:
        return _refuse(f"--duration must be a positive number of seconds, not {args.duration:g}")
    try:
        camera_specs = parse_camera_specs(args.workspace_camera)
    except ValueError as exc:
        return _refuse(str(exc))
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
        mapping_name = choose_mapping(args.mapping, profile)
        device = make_device(args.device, profile, **device_options(args, realtime=True))
    except (ProfileError, ValueError) as exc:
        return _refuse(str(exc))
    try:
        source = open_source(args.source, paced=not args.fast)
    except SourceError as exc:
        return _refuse(str(exc))

    live = _live_setup(mapping_name, profile, device, demo_source=args.source == "demo")
    mapping, modes = live.mapping, live.modes
    library = DemoLibrary()

    def make_info() -> DemoInfo:
        return DemoInfo(profile.name, profile.arm_joints, __version__, now_utc_iso(), source=args.source,
                        mapping=live.mapping_json, calibration=live.calibration, scene=device.scene_name,
                        nominal_rate_hz=source.fps or 1.0 / LiveControlConfig().nominal_dt_s)

    def make_recorder(info: DemoInfo, on_error):  # type: ignore[no-untyped-def]
        if out is not None:
            return DemoWriter(out, info, on_error=on_error)
        return library.create_writer(info, on_error=on_error)

    def mode_now() -> tuple[str | None, float | None]:
        if modes is None:
            return None, None
        snap = modes.snapshot()
        return snap.mode.value, snap.grasp_margin

    teach = TeachMachine(make_info, make_recorder, probe=device_probe(device), mode_source=mode_now)
    from handteach.commands.track import announce_vr, connect_or_release

    if not connect_or_release(device, source, "record"):
        return 2
    try:
        cameras = WorkspaceCameras.from_specs(camera_specs, device=device, ros_options=ros_camera_options(args))
        cameras.start()
    except CameraError as exc:
        device.disconnect()
        source.close()
        return _refuse(str(exc))
    cameras.feed(teach)
    if live.demo_act_workspace is not None:
        from handteach.tracking.cartesian_demo_hand import pick_and_place_act

        # from where the arm stands now: the clutch engages there
        act = pick_and_place_act(mapping.robot, mapping.scene, device.state().q_rad,
                                 live.demo_act_workspace, image_size=source.image_size,
                                 time_scale=DEMO_ACT_TIME_SCALE)
        source.close()
        source = open_source("demo", paced=not args.fast, act=act)
    announce_vr(source, "record")
    controller = LiveController(device, mapping, live.live_config)

    def update_modes(event: CommandEvent) -> None:
        modes.update(event.q_rad, event.gripper_closed, event.capture_time_s,
                     getattr(mapping, "last_recommendation", None))

    if modes is not None:
        controller.add_observer(update_modes)     # before the recorder: the step gets this mode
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
        cameras.stop()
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
        cameras.stop()
        device.disconnect()
    path = teach.last_path
    error = None
    if path is not None:
        teach.wait_recorder_closed(10.0)
    summary: dict[str, Any] = {
        "file": str(path) if path else None, "message": message, "robot": profile.name, "mapping": mapping_name,
        "scene": device.scene_name, "frames": tracker.stats.tracked, "detected": tracker.stats.detected,
        "commands": controller.stats.commands, "tracker_error": tracker.error, "failed_grasps": live.failed_grasps}
    if controller.stats.observer_errors:
        summary["observer_errors"] = controller.stats.observer_errors   # mode or recorder updates that failed
    camera_integrity: dict[str, Any] = {}
    if path is not None and path.exists():
        try:
            demo = library.load(path)
            summary.update(steps=len(demo.steps), duration_s=demo.duration_s, recovered=demo.recovered,
                           modes=demo.mode_sequence())
            if cameras:
                camera_integrity.update({c.name: c for c in demo.integrity().cameras})
                summary["cameras"] = {
                    name: {**figures, "recorded": demo.cameras[name].frames if name in demo.cameras else 0,
                           **({"integrity": camera_integrity[name].to_json()} if name in camera_integrity else {})}
                    for name, figures in cameras.summary().items()}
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
        if summary.get("modes"):
            print(f"grasp modes: {' → '.join(summary['modes'])}")
        for reason in live.failed_grasps:
            print(f"grasp failed: {reason}")
        if summary.get("observer_errors"):
            print(f"{summary['observer_errors']} grasp-mode or recorder updates failed", file=sys.stderr)
        if path is not None and summary.get("steps"):
            print(f"saved {path} ({summary['steps']} steps, {summary['duration_s']:.1f} s)")
        for name, figures in (summary.get("cameras") or {}).items():
            warnings = ", ".join(camera_integrity[name].warnings()) if name in camera_integrity else ""
            stopped = f"; stopped: {figures['error']}" if figures["error"] else ""
            print(f"workspace camera {name}: {figures['recorded']} frames recorded"
                  + (f"; {warnings}" if warnings else "") + stopped)
    return 0 if summary.get("steps") else 1
