"""``handteach ros-sim``: the simulated arm as a ROS arm, for rehearsals and tests.

Offers exactly the real driver's topics and actions (see ``devices/ros/sim_arm.py``) on the
master given by ``--ros-master`` (default ``$ROS_MASTER_URI``) until Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from handteach.commands.device_options import add_device_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="px100", help="arm profile (px100, panda, …)")
    add_device_arguments(parser, ros_only=True)
    parser.add_argument("--scene", default=None, help="scene (default: the arm's own)")
    from handteach.commands.track import positive_seconds

    parser.add_argument("--duration", type=positive_seconds, default=None, metavar="S", help="stop after S seconds")


def run(args: argparse.Namespace) -> int:
    from handteach.devices.base import DeviceError
    from handteach.devices.ros.sim_arm import RosSimArm
    from handteach.robot.profile import ProfileError, load_profile

    try:
        profile = load_profile(args.robot)
        arm = RosSimArm(profile, master_uri=args.ros_master, robot_name=args.robot_name, scene=args.scene)
    except (ProfileError, ValueError) as exc:
        print(f"handteach ros-sim: {exc}", file=sys.stderr)
        return 2
    try:
        arm.start()
    except DeviceError as exc:
        print(f"handteach ros-sim: {exc}", file=sys.stderr)
        return 1
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    topics = ", ".join(sorted(arm.settings.topics.values()))
    print(f"ros-sim: {profile.display_name} on {arm.settings.master_uri} ({topics})", flush=True)
    started = time.monotonic()
    try:
        while not done.wait(0.1):
            if not arm.alive:
                break
            if args.duration is not None and time.monotonic() - started >= args.duration:
                break
    except KeyboardInterrupt:
        pass
    error = arm.error or (arm.link.error if not arm.link.alive else None)
    arm.stop()
    if error and not done.is_set():
        print(f"handteach ros-sim: {error}", file=sys.stderr)
        return 1
    return 0
