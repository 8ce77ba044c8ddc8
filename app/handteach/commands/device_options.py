"""The arm options every command that drives an arm shares: --device, the ROS connection and,
for the live commands, --mapping."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from handteach.robot.profile import RobotProfile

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


def add_mapping_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mapping", default=None, choices=("joint", "cartesian"),
                        help="joint: Seed B's gestures (4-joint arms); cartesian: the retargeting QP "
                             "(default: joint for the px100, cartesian for other arms)")


def choose_mapping(requested: str | None, profile: RobotProfile) -> str:
    """The mapping a live command drives the arm with: the one asked for, else the one that fits
    the arm. Raises ValueError for the joint mapping on an arm it cannot drive."""
    # the Seed-B gestures set exactly 4 joints (waist, shoulder, elbow, wrist angle)
    name = requested or ("joint" if profile.dof == 4 else "cartesian")
    if name == "joint" and profile.dof != 4:
        raise ValueError(f"the Seed-B joint mapping drives a 4-joint arm like the px100, "
                         f"not {profile.display_name}; use --mapping cartesian")
    return name


def add_workspace_camera_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workspace-camera", action="append", default=None, metavar="[NAME=]SPEC",
                        help="a camera that sees the workspace, recorded beside the joint states: webcam:N, a video "
                             "file, ros:TOPIC (sensor_msgs/Image or CompressedImage) or sim[:CAMERA] (a scene "
                             "camera of the simulator); NAME defaults to 'workspace'; repeat for more cameras")


def ros_camera_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ROS connection a ros: workspace camera uses: the arm's, when it has one."""
    return {"master_uri": getattr(args, "ros_master", None)}
