"""Cameras placed in a scene file: where they are, where they look, and their pinhole model.

Convention (OpenCV's, what camera calibration and marker detection use):

- the **optical frame** of a camera has its origin at the centre of projection, **x to the
  right** of the image, **y down** the image, **z forward** along the optical axis;
- a point ``p_camera = T_base_to_camera · p_base`` projects to the pixel
  ``(u, v, 1)ᵀ ∝ K · p_camera`` with ``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]``;
- pixel coordinates are OpenCV's: ``(0, 0)`` is the *centre* of the top-left pixel, u to the
  right, v down; the principal point is the image centre, ``cx = (width - 1) / 2``,
  ``cy = (height - 1) / 2``; pixels are square, ``f = (height / 2) / tan(vertical_fov / 2)``;
  no lens distortion.

A camera is fixed in the robot base frame, or mounted on an arm link (it moves with the
link); its pose is given in that parent frame, either as a position and a point it looks at
(the image's up is the parent's +z, as near as the viewing direction allows) or as a
position and roll-pitch-yaw angles of the optical frame (URDF's convention,
``R = Rz(yaw) · Ry(pitch) · Rx(roll)``; all zero: the camera looks along the parent's +z with
the image's x along the parent's +x).

In a scene file::

    [[cameras]]
    name = "workspace"                 # lowercase letters, digits, _
    position_m = [0.75, 0.35, 0.45]    # in the base frame, or the link's when link is given
    look_at_m = [0.17, 0.0, 0.05]      # or: rpy_rad = [r, p, y]
    link = ""                          # optional: an arm link the camera is mounted on
    vertical_fov_deg = 45.0
    width_px = 640
    height_px = 480
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

CAMERA_NAME_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}$")
CAMERA_KEYS = frozenset({"name", "position_m", "look_at_m", "rpy_rad", "link", "vertical_fov_deg", "width_px",
                         "height_px"})
MAX_IMAGE_PX = 4096


class SceneCameraError(ValueError):
    """A camera in a scene file is wrong; the message names the file, the camera and the field."""


def matrix_rows(T: FloatArray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in np.asarray(T, dtype=float))


def rpy_matrix(rpy_rad: Iterable[float]) -> FloatArray:
    """R = Rz(yaw) · Ry(pitch) · Rx(roll) (URDF's fixed-axis roll, pitch, yaw)."""
    r, p, y = (float(v) for v in rpy_rad)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def look_at_rotation(position_m: Iterable[float], target_m: Iterable[float],
                     up: Iterable[float] = (0.0, 0.0, 1.0)) -> FloatArray:
    """R_optical_to_parent of a camera at position looking at target: z forward, x right, y down,
    with the image's up (−y) as close to ``up`` as the viewing direction allows."""
    z = np.asarray(target_m, dtype=float) - np.asarray(position_m, dtype=float)
    distance = float(np.linalg.norm(z))
    if distance < 1e-6:
        raise ValueError("the camera looks at its own position")
    z /= distance
    x = np.cross(z, np.asarray(up, dtype=float))
    if float(np.linalg.norm(x)) < 1e-6:
        raise ValueError("the camera looks straight along the up direction (+z): give rpy_rad instead")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


@dataclass(frozen=True)
class SceneCamera:
    """One camera of a scene; see the module docstring for its frames."""

    name: str
    # the optical frame in the base frame or in ``link``'s: a 4x4 as rows (a value, so scenes compare)
    pose_in_parent: tuple[tuple[float, ...], ...]
    vertical_fov_deg: float
    width_px: int
    height_px: int
    link: str = ""                        # "" : fixed in the base frame

    @property
    def T_camera_to_parent(self) -> FloatArray:
        return np.array(self.pose_in_parent, dtype=float)

    @property
    def frame_id(self) -> str:
        """The name of its optical frame (``<name>_optical``), as images and calibration carry it."""
        return f"{self.name}_optical"

    @property
    def focal_px(self) -> float:
        return 0.5 * self.height_px / math.tan(math.radians(self.vertical_fov_deg) / 2.0)

    def K(self) -> FloatArray:
        """The 3x3 intrinsic matrix (OpenCV pixel convention, no distortion)."""
        f = self.focal_px
        return np.array([[f, 0.0, (self.width_px - 1) / 2.0], [0.0, f, (self.height_px - 1) / 2.0],
                         [0.0, 0.0, 1.0]])

    def T_camera_to_base(self, link_pose: Callable[[str], FloatArray] | Mapping[str, FloatArray] | None = None
                         ) -> FloatArray:
        """T_camera_to_base (4x4) of the optical frame. A link-mounted camera needs its link's
        T_link_to_base: ``link_pose(link)`` or a mapping of link poses (see
        :func:`camera_to_base` for the arm's joint positions)."""
        if not self.link:
            return np.array(self.T_camera_to_parent, dtype=float)
        if link_pose is None:
            raise ValueError(f"camera '{self.name}' is on link '{self.link}': its pose needs the link's pose")
        T_link = link_pose[self.link] if isinstance(link_pose, Mapping) else link_pose(self.link)
        return np.asarray(T_link, dtype=float) @ self.T_camera_to_parent

    def project(self, points_base_m: FloatArray, T_camera_to_base: FloatArray | None = None) -> FloatArray:
        """(n, 2) pixels [u, v] of (n, 3) points in the base frame (a fixed camera needs no pose)."""
        T = self.T_camera_to_base() if T_camera_to_base is None else np.asarray(T_camera_to_base, dtype=float)
        p = np.atleast_2d(np.asarray(points_base_m, dtype=float))
        p_camera = (p - T[:3, 3]) @ T[:3, :3]       # R^T (p - t), row by row
        uvw = p_camera @ self.K().T
        return uvw[:, :2] / uvw[:, 2:3]


def camera_to_base(camera: SceneCamera, kinematics: object, q_rad: FloatArray, gripper_width_m: float) -> FloatArray:
    """T_camera_to_base for the arm at ``q_rad`` with the gripper at ``gripper_width_m``;
    ``kinematics`` is a :class:`~handteach.robot.kinematics.LinkKinematics` of the arm."""
    if not camera.link:
        return camera.T_camera_to_base()
    link_pose = kinematics.link_pose  # type: ignore[attr-defined]
    return camera.T_camera_to_base(lambda link: link_pose(q_rad, gripper_width_m, link))


def _numbers(raw: dict, key: str, n: int, where: str) -> tuple[float, ...]:
    value = raw.get(key)
    try:
        numbers = tuple(float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        numbers = ()
    if len(numbers) != n or not all(math.isfinite(v) for v in numbers):
        raise SceneCameraError(f"{where}: {key} needs {n} finite numbers, has {value!r}")
    return numbers


def _int(raw: dict, key: str, default: int, where: str) -> int:
    value = raw.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not 16 <= value <= MAX_IMAGE_PX:
        raise SceneCameraError(f"{where}: {key} must be a whole number of pixels from 16 to {MAX_IMAGE_PX}, "
                               f"has {value!r}")
    return value


def parse_camera(raw: object, file_name: str, index: int) -> SceneCamera:
    """One ``[[cameras]]`` table; raises :class:`SceneCameraError` naming the file, camera and field."""
    if not isinstance(raw, dict):
        raise SceneCameraError(f"{file_name}: cameras[{index}] must be a table ([[cameras]])")
    name = raw.get("name")
    where = f"{file_name}: camera {name!r}" if name else f"{file_name}: cameras[{index}]"
    if not isinstance(name, str) or not CAMERA_NAME_RE.match(name):
        raise SceneCameraError(f"{where}: name must be lowercase letters, digits or _ (starting with a letter, "
                               f"at most 32), has {name!r}")
    unknown = sorted(set(raw) - CAMERA_KEYS)
    if unknown:
        raise SceneCameraError(f"{where}: unknown field {', '.join(unknown)} "
                               f"(fields: {', '.join(sorted(CAMERA_KEYS))})")
    position = np.array(_numbers(raw, "position_m", 3, where))
    if ("look_at_m" in raw) == ("rpy_rad" in raw):
        raise SceneCameraError(f"{where}: give exactly one of look_at_m and rpy_rad")
    if "look_at_m" in raw:
        try:
            R = look_at_rotation(position, _numbers(raw, "look_at_m", 3, where))
        except ValueError as exc:
            raise SceneCameraError(f"{where}: look_at_m: {exc}") from None
    else:
        R = rpy_matrix(_numbers(raw, "rpy_rad", 3, where))
    fov = raw.get("vertical_fov_deg", 45.0)
    if isinstance(fov, bool) or not isinstance(fov, int | float) or not 1.0 <= float(fov) <= 170.0:
        raise SceneCameraError(f"{where}: vertical_fov_deg must be a number of degrees from 1 to 170, has {fov!r}")
    link = raw.get("link", "")
    if not isinstance(link, str):
        raise SceneCameraError(f"{where}: link must be a link name, has {link!r}")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, position
    return SceneCamera(name=name, pose_in_parent=matrix_rows(T), vertical_fov_deg=float(fov),
                       width_px=_int(raw, "width_px", 640, where), height_px=_int(raw, "height_px", 480, where),
                       link=link)


def parse_cameras(raw: object, file_name: str) -> tuple[SceneCamera, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise SceneCameraError(f"{file_name}: cameras must be a list of tables ([[cameras]])")
    cameras = tuple(parse_camera(entry, file_name, i) for i, entry in enumerate(raw))
    names = [c.name for c in cameras]
    for name in names:
        if names.count(name) > 1:
            raise SceneCameraError(f"{file_name}: two cameras are named {name!r}")
    return cameras


def check_camera_links(cameras: Iterable[SceneCamera], links: Iterable[str], robot: str, file_name: str) -> None:
    """Every link-mounted camera is on a link of this arm; raises SceneCameraError naming it."""
    known = list(links)
    for camera in cameras:
        if camera.link and camera.link not in known:
            raise SceneCameraError(f"{file_name}: camera {camera.name!r}: link {camera.link!r} is not a link of "
                                   f"{robot} (links: {', '.join(known)})")
