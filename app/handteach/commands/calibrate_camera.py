"""``handteach calibrate-camera``: a workspace camera's intrinsics from a ChArUco board, and its
pose in the arm's base frame from the board lying on the table at known places.

- ``--camera webcam:N`` / ``ros:TOPIC``: show the printed board at varied poses; a view is kept
  when the board holds still (with what the set still needs); ``FILE``: a video of that;
  ``sim[:NAME]``: the simulated workspace camera of ``--robot``'s default scene, the board held
  at operator-like poses and laid on the table (the figures are compared with the scene's camera).
- ``--table-view IMAGE@X,Y,YAW_DEG``: a picture of the board lying face up on the table, its
  centre at (X, Y) [m] in the base frame and turned by YAW_DEG about z (0: the board's columns
  along +x); repeat for several places. Without one (and not ``sim``) only intrinsics are fitted.
- ``--write-board PATH.pdf|PATH.png``: write the board to print at its exact size, and stop.

The fit is refused with what to do when the views are poor; the result is saved as a camera
calibration profile (``--save NAME``).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

NAME = "handteach calibrate-camera"
STEADY_PX = 1.5          # a live board moved less than this between frames: held still
KEEP_EVERY_S = 0.7       # live: at most a view this often


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--camera", default="sim", help="webcam:N, a video file, ros:TOPIC or sim[:NAME] (default sim)")
    parser.add_argument("--board", default=None, metavar="SPEC",
                        help="the ChArUco board shown: COLSxROWS:SQUARE_MM:MARKER_MM[:DICT] "
                             "(default 7x5:33:25:DICT_5X5_100)")
    parser.add_argument("--table-board", default=None, metavar="SPEC",
                        help="the board laid on the table, if another (default: --board; sim: one sized for the arm)")
    parser.add_argument("--table-view", action="append", default=[], metavar="IMAGE@X,Y,YAW_DEG",
                        help="a picture of the board on the table and where it lies (repeatable)")
    parser.add_argument("--robot", default="px100", help="the arm whose base frame the pose is in (default px100)")
    parser.add_argument("--views", type=int, default=24, help="views to collect (default 24)")
    parser.add_argument("--seed", type=int, default=0, help="sim: the board poses' random seed")
    parser.add_argument("--timeout", type=float, default=300.0, metavar="S", help="live: give up after S seconds")
    parser.add_argument("--save", default=None, metavar="NAME", help="profile name (default camera-DATE-TIME)")
    parser.add_argument("--no-save", action="store_true", help="print the result, save nothing")
    parser.add_argument("--write-board", default=None, metavar="PATH", help="write the board (.pdf or .png) and stop")
    parser.add_argument("--paper", default="a4", help="the PDF's paper: a4, a3 or letter (default a4)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _fail(message: str, code: int = 2) -> int:
    print(f"{NAME}: {message}", file=sys.stderr)
    return code


def _parse_table_view(text: str) -> tuple[Path, tuple[float, float], float]:
    path, sep, where = text.rpartition("@")
    try:
        x, y, yaw = (float(v) for v in where.split(","))
    except ValueError:
        raise ValueError(f"--table-view {text!r}: give IMAGE@X,Y,YAW_DEG, e.g. table.png@0.3,0,0") from None
    if not sep or not path:
        raise ValueError(f"--table-view {text!r}: give IMAGE@X,Y,YAW_DEG")
    return Path(path), (x, y), math.radians(yaw)


def run(args: argparse.Namespace) -> int:
    from handteach.devices.cameras.base import parse_camera_spec
    from handteach.vision.charuco import DEFAULT_BOARD_TEXT, BoardError, parse_board_spec

    try:
        spec = parse_board_spec(args.board or DEFAULT_BOARD_TEXT)
    except BoardError as exc:
        return _fail(str(exc))
    if args.write_board:
        return _write_board(spec, Path(args.write_board), args.paper)
    try:
        camera_spec = parse_camera_spec(args.camera)
        table_views = [_parse_table_view(t) for t in args.table_view]
    except ValueError as exc:
        return _fail(str(exc))
    if args.views < 10:
        return _fail(f"--views {args.views}: at least 10 are needed for a calibration")
    if not args.timeout > 0:
        return _fail(f"--timeout {args.timeout:g}: must be positive (seconds)")
    from handteach.robot.profile import ProfileError, load_profile

    try:
        load_profile(args.robot)
    except ProfileError as exc:
        return _fail(str(exc))
    from handteach.mapping.calibration import calibrations_dir
    from handteach.paths import UnwritableFolderError, check_writable_folder
    from handteach.vision.camera_profile import CameraProfileError, check_camera_profile_name

    name = args.save or "camera-" + dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    try:
        name = check_camera_profile_name(name)
    except CameraProfileError as exc:
        return _fail(f"--save: {exc}")
    folder = None
    if not args.no_save:
        try:
            folder = check_writable_folder(calibrations_dir() / "cameras", create=True)
        except UnwritableFolderError as exc:
            return _fail(f"cannot save calibrations: {exc}")
    progress = sys.stderr if args.json else sys.stdout
    try:
        if camera_spec.kind == "sim":
            report, profile = _run_sim(args, camera_spec.target, name, progress)
        else:
            report, profile = _run_live(args, camera_spec, spec, table_views, name, progress)
    except _Refused as exc:
        return _fail(f"{exc}; nothing saved", 1)
    if folder is not None:
        from handteach.vision.camera_profile import save_camera_profile

        try:
            path = save_camera_profile(profile, folder)
        except OSError as exc:
            return _fail(f"cannot save camera calibration '{name}': {exc}", 1)
        report["profile"] = {"name": name, "path": str(path)}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print_report(report)
    return 0


class _Refused(Exception):  # noqa: N818
    """A calibration step refused; the message says why and what to do."""


def _write_board(spec: Any, path: Path, paper: str) -> int:
    from handteach.vision.charuco import BoardError, write_board_pdf, write_board_png

    try:
        if path.suffix.lower() == ".pdf":
            write_board_pdf(spec, path, paper)
        elif path.suffix.lower() == ".png":
            write_board_png(spec, path)
        else:
            return _fail(f"--write-board {path}: a .pdf or a .png")
    except BoardError as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"cannot write {path}: {exc}", 1)
    w, h = spec.image_extent_m()
    print(f"wrote {path}: board {spec.text}, {w * 1000:.1f} x {h * 1000:.1f} mm; print at 100 % and check that a "
          f"square measures {spec.square_m * 1000:g} mm")
    return 0


def _intrinsics_json(intr: Any) -> dict[str, Any]:
    return {"width_px": intr.width_px, "height_px": intr.height_px, "fx": intr.fx, "fy": intr.fy,
            "cx": float(intr.K[0, 2]), "cy": float(intr.K[1, 2]), "dist": intr.dist.tolist(), "rms_px": intr.rms_px,
            "views": len(intr.per_view_rms_px), "per_view_rms_px": list(intr.per_view_rms_px),
            "per_view_tilt_deg": list(intr.per_view_tilt_deg)}


def _extrinsics_json(ext: Any) -> dict[str, Any] | None:
    if ext is None:
        return None
    return {"method": ext.method, "T_camera_to_base": ext.T_camera_to_base.tolist(), "rms_px": ext.rms_px,
            "residual_mm": list(ext.residual_mm), "residual_deg": list(ext.residual_deg), "sigma_mm": ext.sigma_mm,
            "sigma_deg": ext.sigma_deg}


def _run_sim(args: argparse.Namespace, camera_name: str, name: str, progress: Any) -> tuple[dict[str, Any], Any]:
    import numpy as np

    from handteach.devices.cameras.sim_calibration import INTRINSICS_BOARD, TABLE_BOARDS, calibrate_in_sim
    from handteach.devices.cameras.sim_render import SimSceneRenderer
    from handteach.robot.profile import ProfileError, load_profile
    from handteach.robot.scene import load_scene
    from handteach.vision.camera_profile import CameraProfile
    from handteach.vision.extrinsics import ExtrinsicsError
    from handteach.vision.intrinsics import IntrinsicsError, rotation_angle_deg

    try:
        robot = load_profile(args.robot)
        scene = load_scene(robot.default_scene)
        camera = scene.camera(camera_name)
    except (ProfileError, KeyError, ValueError, OSError) as exc:
        raise _Refused(str(exc).strip("'\"")) from None
    if camera.link:
        raise _Refused(f"camera {camera.name!r} rides on {camera.link}: a board fit needs a fixed camera")
    print(f"simulated camera {camera.name} of {scene.file_name}: {args.views} board views, then the board on the "
          "table", file=progress, flush=True)
    started = time.monotonic()
    with SimSceneRenderer(robot, scene) as renderer:
        try:
            result = calibrate_in_sim(renderer, camera, np.random.default_rng(args.seed), views=args.views)
        except (IntrinsicsError, ExtrinsicsError) as exc:
            raise _Refused(f"the fit was refused: {exc}") from None
    intr, ext = result.intrinsics, result.extrinsics
    K_true, T_true = camera.K(), camera.T_camera_to_base()
    truth = {"fx_err_pct": 100.0 * (intr.fx / K_true[0, 0] - 1.0), "fy_err_pct": 100.0 * (intr.fy / K_true[1, 1] - 1.0),
             "cx_err_px": float(intr.K[0, 2] - K_true[0, 2]), "cy_err_px": float(intr.K[1, 2] - K_true[1, 2]),
             "extrinsics_err_mm": 1000.0 * float(np.linalg.norm(ext.T_camera_to_base[:3, 3] - T_true[:3, 3])),
             "extrinsics_err_deg": rotation_angle_deg(ext.T_camera_to_base[:3, :3].T @ T_true[:3, :3])}
    table_board = args.table_board or TABLE_BOARDS[robot.name].board
    report = {"camera": f"sim:{camera.name}", "robot": robot.name, "board": INTRINSICS_BOARD,
              "table_board": table_board, "views_offered": result.views_offered, "views_kept": result.views_kept,
              "intrinsics": _intrinsics_json(intr), "extrinsics": _extrinsics_json(ext), "truth": truth,
              "seconds": time.monotonic() - started}
    profile = CameraProfile(name, f"sim:{camera.name}", INTRINSICS_BOARD, intr, ext, robot.name)
    return report, profile


def _run_live(args: argparse.Namespace, camera_spec: Any, spec: Any, table_views: list[Any], name: str,
              progress: Any) -> tuple[dict[str, Any], Any]:
    import cv2
    import numpy as np

    from handteach.devices.cameras import CameraEnded, CameraError, open_camera
    from handteach.vision.camera_profile import CameraProfile
    from handteach.vision.charuco import BoardDetector, BoardError, board_on_table, parse_board_spec
    from handteach.vision.extrinsics import ExtrinsicsError, extrinsics_from_board
    from handteach.vision.intrinsics import IntrinsicsError, ViewCollection, calibrate_intrinsics

    detector = BoardDetector(spec)
    try:
        source = open_camera(camera_spec)
        source.open()
    except CameraError as exc:
        raise _Refused(str(exc)) from None
    collection: ViewCollection | None = None
    offered = 0
    previous = None
    last_kept_s = -math.inf
    started = time.monotonic()
    live = camera_spec.kind in ("webcam", "ros")
    try:
        while time.monotonic() - started < args.timeout:
            try:
                image = source.read(1.0)
            except CameraEnded:
                break
            except CameraError as exc:
                raise _Refused(str(exc)) from None
            if image is None:
                continue
            frame = image.image_bgr if image.image_bgr is not None else cv2.imdecode(
                np.frombuffer(image.jpeg or b"", dtype=np.uint8), cv2.IMREAD_COLOR)
            view = detector.detect(frame)
            if collection is None:
                collection = ViewCollection(spec, view.image_size)
            steady = previous is not None and _moved_px(previous, view) < STEADY_PX
            previous = view
            if live and not (steady and time.monotonic() - last_kept_s > KEEP_EVERY_S):
                continue
            if view.count == 0:
                continue
            offered += 1
            verdict = collection.offer(view)
            if verdict.kept:
                last_kept_s = time.monotonic()
                tilt = "" if verdict.tilt_deg is None else f", tilted {verdict.tilt_deg:.0f}°"
                print(f"view {len(collection.views)}: {view.count} corners{tilt}; {collection.feedback()}",
                      file=progress, flush=True)
            elif live:
                print(f"  not kept: {verdict.reason}", file=progress, flush=True)
            if len(collection.views) >= args.views and collection.feedback() == "ready to calibrate":
                break
    finally:
        source.close()
    if collection is None:
        raise _Refused(f"{source.label} gave no image")
    try:
        intr = calibrate_intrinsics(collection)
    except IntrinsicsError as exc:
        raise _Refused(f"the intrinsics were refused: {exc}") from None
    ext = None
    if table_views:
        try:
            table_spec = parse_board_spec(args.table_board) if args.table_board else spec
        except BoardError as exc:
            raise _Refused(str(exc)) from None
        table_detector = BoardDetector(table_spec)
        pairs = []
        for path, center, yaw in table_views:
            picture = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if picture is None:
                raise _Refused(f"--table-view: cannot read the image {path}")
            pairs.append((table_detector.detect(picture), board_on_table(table_spec, center, yaw)[1]))
        try:
            ext = extrinsics_from_board(intr, table_spec, pairs)
        except ExtrinsicsError as exc:
            raise _Refused(f"the camera's pose was refused: {exc}") from None
    report = {"camera": camera_spec.text, "robot": args.robot if ext is not None else "", "board": spec.text,
              "views_offered": offered, "views_kept": len(collection.views), "intrinsics": _intrinsics_json(intr),
              "extrinsics": _extrinsics_json(ext), "seconds": time.monotonic() - started}
    return report, CameraProfile(name, camera_spec.text, spec.text, intr, ext, args.robot if ext is not None else "")


def _moved_px(a: Any, b: Any) -> float:
    import numpy as np

    common, ia, ib = np.intersect1d(a.corner_ids, b.corner_ids, return_indices=True)
    if len(common) < 4:
        return math.inf
    return float(np.median(np.linalg.norm(a.corners_px[ia] - b.corners_px[ib], axis=1)))


def _print_report(report: dict[str, Any]) -> None:
    intr = report["intrinsics"]
    print(f"camera {report['camera']}: {intr['width_px']}x{intr['height_px']} px, {report['views_kept']} views kept "
          f"of {report['views_offered']}")
    print(f"  fx {intr['fx']:.2f}  fy {intr['fy']:.2f}  cx {intr['cx']:.2f}  cy {intr['cy']:.2f} px; "
          f"distortion {[round(v, 4) for v in intr['dist']]}")
    print(f"  reprojection {intr['rms_px']:.3f} px RMS; per view: "
          + " ".join(f"{v:.2f}" for v in intr["per_view_rms_px"]))
    ext = report["extrinsics"]
    if ext is None:
        print("camera → base: not fitted (give --table-view IMAGE@X,Y,YAW_DEG)")
    else:
        t = [row[3] for row in ext["T_camera_to_base"][:3]]
        print(f"camera → base ({ext['method']}): position {[round(v, 4) for v in t]} m, reprojection "
              f"{ext['rms_px']:.2f} px, ±{ext['sigma_mm']:.1f} mm ±{ext['sigma_deg']:.2f}° (1σ)")
        print("  per view: " + ", ".join(f"{mm:.2f} mm {deg:.2f}°" for mm, deg in
                                          zip(ext["residual_mm"], ext["residual_deg"], strict=True)))
    truth = report.get("truth")
    if truth:
        print(f"against the simulator: fx {truth['fx_err_pct']:+.3f} %, camera pose "
              f"{truth['extrinsics_err_mm']:.2f} mm {truth['extrinsics_err_deg']:.3f}°")
    if "profile" in report:
        print(f"saved camera calibration '{report['profile']['name']}': {report['profile']['path']}")
