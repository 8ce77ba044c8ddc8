"""A workspace camera's calibration profile: its intrinsics and its pose in the arm's base frame.

Saved as JSON (``<name>.camera.json``, in a folder of their own beside the hand calibrations)
with a SHA-256 of its content: a file edited by hand, cut short or otherwise damaged is
refused by name, never half-used. Every field is checked on loading (shapes, finite numbers, a rotation that is one).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.vision.extrinsics import Extrinsics
from handteach.vision.intrinsics import Intrinsics

FloatArray = NDArray[np.float64]

FORMAT = "handteach-camera-calibration"
VERSION = 1
SUFFIX = ".camera.json"
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9 ._+-]{0,79}$")


class CameraProfileError(ValueError):
    """A camera calibration cannot be used; the message names it and says why."""


@dataclass(frozen=True)
class CameraProfile:
    name: str
    camera: str                    # what was calibrated: webcam:0, ros:/topic, sim:workspace, a file
    board: str                     # the board spec text the views were taken of
    intrinsics: Intrinsics
    extrinsics: Extrinsics | None = None
    robot: str = ""                # the arm whose base frame T_camera_to_base is in ("" without extrinsics)

    def to_json(self) -> dict[str, Any]:
        i = self.intrinsics
        body: dict[str, Any] = {
            "format": FORMAT, "version": VERSION, "name": self.name, "camera": self.camera, "board": self.board,
            "robot": self.robot,
            "intrinsics": {"width_px": i.width_px, "height_px": i.height_px, "K": i.K.tolist(),
                           "dist": i.dist.tolist(), "rms_px": i.rms_px, "per_view_rms_px": list(i.per_view_rms_px),
                           "per_view_tilt_deg": list(i.per_view_tilt_deg)},
            "extrinsics": None,
        }
        e = self.extrinsics
        if e is not None:
            body["extrinsics"] = {
                "T_camera_to_base": e.T_camera_to_base.tolist(), "method": e.method, "rms_px": e.rms_px,
                "residual_mm": list(e.residual_mm), "residual_deg": list(e.residual_deg), "sigma_mm": e.sigma_mm,
                "sigma_deg": e.sigma_deg,
                "T_marker_to_gripper": None if e.T_marker_to_gripper is None else e.T_marker_to_gripper.tolist()}
        body["sha256"] = _digest(body)
        return body


def _digest(body: dict[str, Any]) -> str:
    content = {k: v for k, v in body.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _matrix(raw: Any, shape: tuple[int, ...], what: str) -> FloatArray:
    try:
        a = np.array(raw, dtype=float)
    except (TypeError, ValueError):
        raise CameraProfileError(f"{what} is not a matrix of numbers") from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise CameraProfileError(f"{what} must be {'x'.join(map(str, shape))} finite numbers")
    return a


def _number(raw: Any, what: str, minimum: float = 0.0) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float) or not math.isfinite(raw) or raw < minimum:
        raise CameraProfileError(f"{what} must be a number of at least {minimum:g}, has {raw!r}")
    return float(raw)


def _numbers(raw: Any, what: str) -> tuple[float, ...]:
    if not isinstance(raw, list):
        raise CameraProfileError(f"{what} must be a list of numbers")
    return tuple(_number(v, what) for v in raw)


def _pose(raw: Any, what: str) -> FloatArray:
    T = _matrix(raw, (4, 4), what)
    R = T[:3, :3]
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and abs(np.linalg.det(R) - 1.0) < 1e-6
            and np.allclose(T[3], [0.0, 0.0, 0.0, 1.0])):
        raise CameraProfileError(f"{what} is not a rigid transform")
    return T


def profile_from_json(raw: Any) -> CameraProfile:
    """Checks everything; CameraProfileError says what is wrong (without the profile's name)."""
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise CameraProfileError("not a handteach camera calibration")
    if raw.get("version") != VERSION:
        raise CameraProfileError(f"version {raw.get('version')!r} (this app reads {VERSION})")
    if raw.get("sha256") != _digest(raw):
        raise CameraProfileError("its content does not match its checksum (edited or cut short)")
    try:
        i = raw["intrinsics"]
        width, height = i["width_px"], i["height_px"]
        if not all(isinstance(v, int) and not isinstance(v, bool) and 16 <= v <= 16384 for v in (width, height)):
            raise CameraProfileError("the image size must be whole numbers of pixels")
        K = _matrix(i["K"], (3, 3), "K")
        if not (K[0, 0] > 0 and K[1, 1] > 0 and K[0, 1] == 0 and np.allclose(K[2], [0, 0, 1])):
            raise CameraProfileError("K is not a camera matrix")
        intrinsics = Intrinsics(width, height, K, _matrix(i["dist"], (5,), "dist"), _number(i["rms_px"], "rms_px"),
                                _numbers(i["per_view_rms_px"], "per_view_rms_px"),
                                _numbers(i["per_view_tilt_deg"], "per_view_tilt_deg"))
        extrinsics = None
        e = raw["extrinsics"]
        if e is not None:
            if e["method"] not in ("board", "hand-eye"):
                raise CameraProfileError(f"unknown extrinsics method {e['method']!r}")
            marker = e.get("T_marker_to_gripper")
            extrinsics = Extrinsics(_pose(e["T_camera_to_base"], "T_camera_to_base"), e["method"],
                                    _number(e["rms_px"], "rms_px"), _numbers(e["residual_mm"], "residual_mm"),
                                    _numbers(e["residual_deg"], "residual_deg"), _number(e["sigma_mm"], "sigma_mm"),
                                    _number(e["sigma_deg"], "sigma_deg"),
                                    None if marker is None else _pose(marker, "T_marker_to_gripper"))
        fields = {key: raw[key] for key in ("name", "camera", "board", "robot")}
        if not all(isinstance(v, str) for v in fields.values()):
            raise CameraProfileError("name, camera, board and robot must be text")
        return CameraProfile(fields["name"], fields["camera"], fields["board"], intrinsics, extrinsics,
                             fields["robot"])
    except KeyError as exc:
        raise CameraProfileError(f"the field {exc} is missing") from None
    except TypeError as exc:
        raise CameraProfileError(f"a field has the wrong kind: {exc}") from None


def check_camera_profile_name(name: str) -> str:
    name = name.strip()
    if not _NAME_RE.match(name):
        raise CameraProfileError(f"'{name}' is not a usable name (letters, digits, space . _ + -; at most 80)")
    return name


def camera_profile_path(name: str, folder: Path) -> Path:
    return folder / f"{check_camera_profile_name(name)}{SUFFIX}"


def save_camera_profile(profile: CameraProfile, folder: Path) -> Path:
    """Written atomically: a crash leaves the old file or the new one, never half of one."""
    folder.mkdir(parents=True, exist_ok=True)
    path = camera_profile_path(profile.name, folder)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(profile.to_json(), indent=2))
    tmp.replace(path)
    return path


def load_camera_profile(name: str, folder: Path) -> CameraProfile:
    """The named profile; CameraProfileError naming it when it is missing or damaged."""
    path = camera_profile_path(name, folder)
    if not path.is_file():
        known = camera_profile_names(folder)
        raise CameraProfileError(f"no camera calibration named '{name}'"
                                 + (f" (saved: {', '.join(known)})" if known else ""))
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CameraProfileError(f"camera calibration '{name}' is damaged: not readable JSON ({exc})") from None
    try:
        profile = profile_from_json(raw)
    except CameraProfileError as exc:
        raise CameraProfileError(f"camera calibration '{name}' is damaged: {exc}") from None
    if profile.name != name:
        raise CameraProfileError(f"camera calibration '{name}' is damaged: it calls itself '{profile.name}'")
    return profile


def camera_profile_names(folder: Path) -> list[str]:
    return sorted(p.name[:-len(SUFFIX)] for p in folder.glob(f"*{SUFFIX}")) if folder.is_dir() else []
