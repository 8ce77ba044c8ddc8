"""``handteach gui``: the operator window."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default=None, help="arm profile (px100, panda, …); default: last used")
    parser.add_argument("--device", default=None, choices=("sim", "null", "ros"),
                        help="arm backend (default: last used)")
    parser.add_argument("--ros-master", default=None, metavar="URI", help="--device ros: the ROS master")
    parser.add_argument("--robot-name", default=None, metavar="NAME", help="--device ros: the arm's namespace")
    parser.add_argument("--source", default=None, help="webcam:N, a video or image path, or demo")
    from handteach.commands.device_options import add_workspace_camera_argument

    add_workspace_camera_argument(parser)
    parser.add_argument("--screenshot", default=None, metavar="PNG", help="save the whole window to this file")
    parser.add_argument("--quit-after", type=float, default=None, metavar="SECONDS",
                        help="close the window after this many seconds (with --screenshot: shot first)")


def run(args: argparse.Namespace) -> int:
    from handteach.gui.app import run_gui

    return run_gui(args)
