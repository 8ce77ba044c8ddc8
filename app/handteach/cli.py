"""The ``handteach`` command. Each subcommand lives in ``handteach.commands.<name>``.

Plain ``handteach`` opens the GUI. Subcommand modules are imported only when used, so
``handteach demos list`` does not load MediaPipe or Qt.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from handteach import __version__

# name -> (module, one-line help). Each module defines add_arguments(parser) and run(args) -> int.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "gui": ("handteach.commands.gui", "open the operator window (the default)"),
    "robots": ("handteach.commands.robots", "list the arms handteach knows and their limits"),
    "bench": ("handteach.commands.bench", "run the benchmarks and print their tables"),
    "soak": ("handteach.commands.soak", "the window teaching and replaying for minutes or hours: leaks, stalls"),
    "demos": ("handteach.commands.demos", "list, show, rename or delete recorded demonstrations"),
    "program": ("handteach.commands.program", "check or run a program: demonstrations chosen by gestures"),
    "record": ("handteach.commands.record", "record a demonstration without a window"),
    "play": ("handteach.commands.play", "replay a demonstration on an arm"),
    "export": ("handteach.commands.export", "export demonstrations as a LeRobot v3.0 data set"),
    "report": ("handteach.commands.report", "an HTML report with figures and plots of demonstrations"),
    "validate": ("handteach.commands.validate", "Seed B's pick-and-place validation in simulation"),
    "generate": ("handteach.commands.generate", "many demonstrations from a few, in the physics simulator"),
    "grasp-bench": ("handteach.commands.grasp_bench", "carry objects with the grasp-wrench constraint off and on"),
    "track": ("handteach.commands.track", "track a hand in a camera, video, image or the demo hand"),
    "teleop": ("handteach.commands.teleop", "move the arm live with a tracked hand, no window"),
    "ros-sim": ("handteach.commands.ros_sim", "the simulated arm as a ROS arm (rehearsals, tests)"),
    "parity": ("handteach.commands.parity", "replay one demonstration on the sim and over ROS; compare"),
    "calibrate": ("handteach.commands.calibrate", "calibrate camera → workspace from prompted hand places"),
    "calibrate-camera": ("handteach.commands.calibrate_camera",
                         "a workspace camera's intrinsics and pose in the base frame from a ChArUco board"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="handteach", description="Teach a robot arm pick-and-place with your hand.")
    parser.add_argument("--version", action="version", version=f"handteach {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        sub_parser.set_defaults(_module=module_name)
        importlib.import_module(module_name).add_arguments(sub_parser)
    return parser


def survive_file_size_limit() -> None:
    """A write past the process's file-size limit (``ulimit -f``) fails with EFBIG, as a full disk
    fails with ENOSPC, instead of killing the process (SIGXFSZ's default): the recording stops with
    a message and the window goes on."""
    import signal

    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def main(argv: list[str] | None = None) -> int:
    import multiprocessing

    from handteach.child_process import install_clean_spawn

    multiprocessing.freeze_support()   # the bundled app starts the simulator's process from itself
    install_clean_spawn()              # before any thread imports: children start from a clean path
    survive_file_size_limit()
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version"):
        argv = ["gui", *argv]
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        args = parser.parse_args(["gui"])
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
