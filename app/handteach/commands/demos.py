"""``handteach demos``: the library of recorded demonstrations (list, show, rename, delete) and
their review (tag, trim, note, delete-last). A review lives beside the recording and never
changes it."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dir", type=Path, default=None, help="library folder (default: the user's data folder)")
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    p_list = sub.add_parser("list", help="list the demonstrations")
    p_list.add_argument("--json", action="store_true", help="print JSON")
    p_show = sub.add_parser("show", help="details of one demonstration (a name or a file path)")
    p_show.add_argument("name")
    p_show.add_argument("--json", action="store_true", help="print JSON (steps, duration_s, robot, ...)")
    p_rename = sub.add_parser("rename", help="rename a demonstration (never overwrites)")
    p_rename.add_argument("old")
    p_rename.add_argument("new")
    p_delete = sub.add_parser("delete", help="delete a demonstration")
    p_delete.add_argument("name")
    p_tag = sub.add_parser("tag", help="tag a demonstration success or failure (export leaves failures out)")
    p_tag.add_argument("name")
    p_tag.add_argument("tag", choices=("success", "failure", "none"))
    p_trim = sub.add_parser("trim", help="keep only START..END seconds for replay and export (the file stays whole)")
    p_trim.add_argument("name")
    p_trim.add_argument("--start", type=float, default=None, metavar="S", help="seconds since the first step")
    p_trim.add_argument("--end", type=float, default=None, metavar="S", help="seconds since the first step")
    p_trim.add_argument("--clear", action="store_true", help="remove the trim: the whole recording again")
    p_note = sub.add_parser("note", help="attach a note to a demonstration ('' removes it)")
    p_note.add_argument("name")
    p_note.add_argument("text")
    sub.add_parser("delete-last", help="move the newest demonstration to the library's .deleted folder")


def run(args: argparse.Namespace) -> int:
    from handteach.teach.store import DemoFileError, DemoLibrary

    library = DemoLibrary(args.dir)
    if args.dir is not None and not args.dir.is_dir():
        # a folder the user named must be there (the default one is made by the first recording)
        what = "is not a folder" if args.dir.exists() else "does not exist"
        print(f"handteach demos: library folder {args.dir} {what}", file=sys.stderr)
        return 2
    try:
        if args.action == "list":
            return _list(library, args.json)
        if args.action == "show":
            return _show(library, args.name, args.json)
        if args.action == "rename":
            target = library.rename(args.old, args.new)
            print(f"renamed {args.old} → {target.stem}")
            return 0
        if args.action == "tag":
            review = library.set_tag(args.name, None if args.tag == "none" else args.tag)
            print(f"{args.name}: tag {review.tag or 'none'}")
            return 0
        if args.action == "trim":
            if args.clear:
                review = library.clear_trim(args.name)
            elif args.start is None and args.end is None:
                print("error: trim needs --start and/or --end (or --clear)")
                return 2
            else:
                review = library.set_trim(args.name, args.start, args.end)
            kept = f"{review.trim_s[0]:.3f}–{review.trim_s[1]:.3f} s" if review.trim_s else "the whole recording"
            print(f"{args.name}: keeps {kept} (the recorded file is unchanged)")
            return 0
        if args.action == "note":
            library.set_note(args.name, args.text)
            print(f"{args.name}: note {'saved' if args.text else 'removed'}")
            return 0
        if args.action == "delete-last":
            name = library.delete_last()
            print(f"moved {name} to {library.deleted_folder} (move it back to restore it)")
            return 0
        library.delete(args.name)
        print(f"deleted {args.name}")
        return 0
    except DemoFileError as exc:
        print(f"handteach demos: {exc}", file=sys.stderr)
        return 2


def _list(library, as_json: bool) -> int:  # type: ignore[no-untyped-def]
    entries = library.entries()
    if as_json:
        print(json.dumps([e.to_json() for e in entries], indent=2))
        return 0
    if not entries:
        print(f"no demonstrations in {library.folder}")
        return 0
    print(f"{len(entries)} demonstration(s) in {library.folder}")
    for e in entries:
        if e.steps is None:
            print(f"  {e.name:32s} unreadable: {e.error}")
            continue
        note = "  (recovered: ended without a summary)" if e.recovered else ""
        tag = e.review.tag or "-"
        trim = " trimmed" if e.review.trim_s else ""
        flags = "".join(f"  ! {flag}" for flag in e.flags)
        print(f"  {e.name:32s} {e.robot:8s} {e.modality or '-':6s} {e.steps:6d} steps {e.duration_s:7.1f} s  "
              f"{tag:7s}{trim}  {e.created_utc}{note}{flags}")
    return 0


def _show(library, name: str, as_json: bool) -> int:  # type: ignore[no-untyped-def]
    path = library.resolve(name)
    demo = library.load(name)
    review = library.review(name)
    integrity = demo.integrity()
    info = demo.info
    out = {
        "name": path.stem,
        "path": str(path),
        "robot": info.robot,
        "joint_names": list(info.joint_names),
        "steps": len(demo.steps),
        "duration_s": demo.duration_s,
        "gripper_events": demo.gripper_events,
        "observations": len(demo.observations),
        "app_version": info.app_version,
        "created_utc": info.created_utc,
        "source": info.source,
        "modality": info.modality,
        "mapping": info.mapping,
        "calibration": info.calibration,
        "recovered": demo.recovered,
        "damage": demo.damage,
        "tag": review.tag,
        "trim_s": list(review.trim_s) if review.trim_s else None,
        "note": review.note,
        "replays": list(review.replays),
        "integrity": integrity.to_json(),
        "flags": integrity.warnings(),
    }
    if as_json:
        print(json.dumps(out, indent=2))
        return 0
    for key in ("name", "path", "robot", "steps", "duration_s", "gripper_events", "observations", "app_version",
                "created_utc", "source", "modality"):
        value = out[key]
        print(f"{key:15s} {value:.2f}" if isinstance(value, float) else f"{key:15s} {value}")
    print(f"{'mapping':15s} {out['mapping'].get('name', '-')}")
    print(f"{'tag':15s} {review.tag or '-'}")
    if review.trim_s:
        print(f"{'trim_s':15s} {review.trim_s[0]:.3f}–{review.trim_s[1]:.3f}")
    if review.note:
        print(f"{'note':15s} {review.note}")
    rate = integrity.measured_rate_hz
    nominal = integrity.nominal_rate_hz
    print(f"{'rate':15s} {'-' if rate is None else f'{rate:.1f} Hz'} measured, "
          f"{'-' if nominal is None else f'{nominal:.1f} Hz'} nominal; longest gap {integrity.longest_gap_s:.2f} s; "
          f"{integrity.clock_jumps} clock jump(s)")
    for flag in integrity.warnings():
        print(f"{'!':15s} {flag}")
    if demo.recovered:
        print(f"{'recovered':15s} yes: {demo.damage}")
    return 0
