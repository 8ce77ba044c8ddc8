"""The arm options every command that drives an arm shares: --device and the ROS connection."""

from __future__ import annotations

import argparse
from typing import Any

DEVICE_CHOICES = ("sim", "null", "ros")


def add_device_arguments(parser: argparse.ArgumentParser, ros_only: bool = False) -> None:
    if not ros_only:
        parser.add_argument("--device", default="sim", choices=DEVICE_CHOICES,
                            help="arm backend: sim (PyBullet), null (no arm), ros (an arm over ROS 1)")
    parser.add_argument("--ros-master", default=None, metavar="URI",
                        help="ROS master (default $ROS_MASTER_URI, else http://127.0.0.1:11311)")
    parser.add_argument("--robot-name", default=None, metavar="NAME",
                        help="the arm's ROS namespace, e.g. px100 (default: the profile's)")


def device_options(args: argparse.Namespace, realtime: bool) -> dict[str, Any]:
    """make_device options for the chosen backend."""
    if args.device == "sim":
        return {"realtime": realtime}
    if args.device == "ros":
        return {"master_uri": args.ros_master, "robot_name": args.robot_name}
    return {}
