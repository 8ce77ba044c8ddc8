"""``handteach soak``: the window teaching, recording and replaying for a long time, measured."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=float, required=True, metavar="M",
                        help="how long: a cycle (the demo hand records 10 s, the recording replays in a loop) "
                             "a minute")
    parser.add_argument("--gui", action="store_true",
                        help="show the window (needs a display); without it the window runs offscreen")
    parser.add_argument("--vr-every", type=int, default=4, metavar="N",
                        help="every N-th cycle is taught from an emulated VR headset in headless Chromium "
                             "(default 4; 0: never)")
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR",
                        help="keep the recordings in this new folder (default: a temporary one)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from handteach.bench.soak import SoakConfig, goals_met, soak, table

    if not 0 < args.minutes <= 24 * 60:
        print(f"handteach soak: --minutes must be more than 0 and at most a day, not {args.minutes:g}",
              file=sys.stderr)
        return 2
    if args.vr_every < 0:
        print(f"handteach soak: --vr-every must be 0 or more, not {args.vr_every}", file=sys.stderr)
        return 2
    if args.keep is not None:
        from handteach.paths import UnwritableFolderError, check_writable_folder

        if args.keep.exists():
            print(f"handteach soak: --keep {args.keep} exists; give a new folder", file=sys.stderr)
            return 2
        try:
            check_writable_folder(args.keep, create=True)
        except UnwritableFolderError as exc:
            print(f"handteach soak: --keep: {exc}", file=sys.stderr)
            return 2
    if args.gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY") \
            and not os.environ.get("WAYLAND_DISPLAY"):
        print("handteach soak: --gui needs a display (on a machine without one: xvfb-run -a handteach soak "
              "--gui …, or leave out --gui)", file=sys.stderr)
        return 2
    from handteach.native_output import native_stdout_to_stderr

    with native_stdout_to_stderr():     # PyBullet's URDF warnings would break --json
        result = soak(SoakConfig(minutes=args.minutes, vr_every=args.vr_every, show=args.gui), data_dir=args.keep)
    met = goals_met(result)
    result["goals_met"] = met
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(table(result))
    return 0 if all(met.values()) else 1
