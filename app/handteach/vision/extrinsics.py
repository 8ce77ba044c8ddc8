"""Where a fixed camera is in the arm's base frame (T_camera_to_base), from what it sees.

Two ways:

- **a board at a known pose**: the ChArUco board lies on the table where the base frame puts
  it (against the arm's base plate, on marks); its corners are then points known in the base
  frame, and one perspective-n-point fit over all the views' corners gives the camera's pose.
  Several placements of the board fit together and show how well they agree.
- **hand-eye**: a marker or a small board fixed on the gripper, seen at several prompted arm poses
  (``cv2.calibrateHandEye``, eye-to-hand: the camera does not move): the marker's pose on the
  gripper need not be known, it comes out of the fit too.

Residuals are in millimetres and degrees; a fit whose residuals or whose uncertainty are
beyond the limits is refused with what to do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.vision.charuco import BoardSpec, BoardView
from handteach.vision.intrinsics import Intrinsics, rotation_angle_deg

FloatArray = NDArray[np.float64]

MIN_BOARD_CORNERS = 12
MAX_BOARD_RMS_PX = 1.0
MAX_SIGMA_MM = 3.0           # the fit's own uncertainty (1σ, from the corners' scatter)
MAX_SIGMA_DEG = 0.3
MIN_HAND_EYE_POSES = 5
MIN_HAND_EYE_ROTATION_DEG = 15.0   # the poses must turn the gripper about two axes at least this much
MAX_HAND_EYE_MM = 5.0
MAX_HAND_EYE_DEG = 1.0


class ExtrinsicsError(ValueError):
    """The views do not give a trustworthy camera pose; the message says why and what to do."""


@dataclass(frozen=True)
class Extrinsics:
    T_camera_to_base: FloatArray        # (4, 4) the optical frame in the base frame
    method: str                         # "board" | "hand-eye"
    rms_px: float                       # reprojection over all corners (board) or marker corners (hand-eye)
    residual_mm: tuple[float, ...]      # per view/pose: board: RMS on the board; hand-eye: marker position
    residual_deg: tuple[float, ...]     # per view/pose: how far that view alone turns the camera / the marker
    sigma_mm: float = 0.0               # 1σ of the camera's position from the fit (board)
    sigma_deg: float = 0.0              # ... and of its orientation
    T_marker_to_gripper: FloatArray | None = None   # hand-eye: where the marker sat on the gripper


def _matrix(rvec: Any, tvec: Any) -> FloatArray:
    import cv2

    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return T


def _transform(T: Any, points: Any) -> FloatArray:
    T = np.asarray(T, dtype=float)
    return np.asarray(points, dtype=float) @ T[:3, :3].T + T[:3, 3]


def _pnp(object_points: FloatArray, image_points: FloatArray, intr: Intrinsics, planar_T: FloatArray | None = None
         ) -> FloatArray:
    """T_object_to_camera of points known in the object's frame (refined with Levenberg–Marquardt)."""
    import cv2

    obj = np.ascontiguousarray(object_points, dtype=np.float64)
    img = np.ascontiguousarray(image_points, dtype=np.float64).reshape(-1, 1, 2)
    if planar_T is not None:   # the points lie on a plane: IPPE in its own frame, then into the object's
        local = _transform(np.linalg.inv(planar_T), obj)
        ok, rvec, tvec = cv2.solvePnP(local, img, intr.K, intr.dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            raise ExtrinsicsError("the board's corners do not give a pose")
        T0 = _matrix(rvec, tvec) @ np.linalg.inv(planar_T)
        rvec, tvec = cv2.Rodrigues(T0[:3, :3])[0], T0[:3, 3].reshape(3, 1)
    else:
        ok, rvec, tvec = cv2.solvePnP(obj, img, intr.K, intr.dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            raise ExtrinsicsError("the points do not give a pose")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, intr.K, intr.dist, rvec, tvec)
    return _matrix(rvec, tvec)


def _reprojection_px(T_object_to_camera: FloatArray, object_points: FloatArray, image_points: FloatArray,
                     intr: Intrinsics) -> FloatArray:
    import cv2

    rvec = cv2.Rodrigues(T_object_to_camera[:3, :3])[0]
    projected, _ = cv2.projectPoints(np.asarray(object_points, dtype=np.float64), rvec, T_object_to_camera[:3, 3],
                                     intr.K, intr.dist)
    return np.linalg.norm(projected.reshape(-1, 2) - np.asarray(image_points).reshape(-1, 2), axis=1)


def _pose_sigma(T_base_to_camera: FloatArray, points_base: FloatArray, rms_px: float, intr: Intrinsics
                ) -> tuple[float, float]:
    """1σ of the camera's position [mm] and orientation [deg] from the fit's Jacobian and its scatter."""
    import cv2

    rvec = cv2.Rodrigues(T_base_to_camera[:3, :3])[0]
    _, J = cv2.projectPoints(points_base.astype(np.float64), rvec, T_base_to_camera[:3, 3], intr.K, intr.dist)
    J6 = J[:, :6]
    dof = max(len(points_base) * 2 - 6, 1)
    sigma2 = (rms_px ** 2) * len(points_base) * 2 / dof
    try:
        cov = sigma2 * np.linalg.inv(J6.T @ J6)
    except np.linalg.LinAlgError:
        return math.inf, math.inf
    # the camera's centre is −Rᵀ t: its covariance through the rotation and translation parts
    R = T_base_to_camera[:3, :3]
    t = T_base_to_camera[:3, 3]
    eps = 1e-6
    Jc = np.zeros((3, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        Rk = cv2.Rodrigues(rvec.reshape(3) + d[:3])[0]
        Jc[:, k] = ((-Rk.T @ (t + d[3:])) - (-R.T @ t)) / eps
    cov_c = Jc @ cov @ Jc.T
    sigma_mm = 1000.0 * math.sqrt(max(float(np.trace(cov_c)), 0.0))
    sigma_deg = math.degrees(math.sqrt(max(float(np.trace(cov[:3, :3])), 0.0)))
    return sigma_mm, sigma_deg


def board_pose_in_camera(view: BoardView, spec: BoardSpec, intr: Intrinsics,
                         min_corners: int = MIN_BOARD_CORNERS) -> FloatArray | None:
    """T_board_to_camera of a board seen in one image (a board on the gripper, for hand-eye), or
    None with fewer than ``min_corners`` corners or corners on one line (no trustworthy pose)."""
    if view.count < min_corners:
        return None
    points_px = np.asarray(view.corners_px, dtype=float)
    centred = points_px - points_px.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] < 0.1 * sv[0]:
        return None
    object_points = spec.corners_m()[view.corner_ids]
    try:
        return _pnp(object_points, points_px, intr, planar_T=np.eye(4))
    except ExtrinsicsError:
        return None


def extrinsics_from_board(intr: Intrinsics, spec: BoardSpec, views: list[tuple[BoardView, FloatArray]],
                          max_rms_px: float = MAX_BOARD_RMS_PX, max_sigma_mm: float = MAX_SIGMA_MM,
                          max_sigma_deg: float = MAX_SIGMA_DEG) -> Extrinsics:
    """T_camera_to_base from views of the board, each with the board's T_board_to_base (where it
    lay when that view was taken). ExtrinsicsError says what is wrong and what to do."""
    if not views:
        raise ExtrinsicsError("no view of the board: lay it on the table in view of the camera")
    corners_m = spec.corners_m()
    points, pixels, per_view_points = [], [], []
    for i, (view, T_board) in enumerate(views):
        if view.image_size != (intr.width_px, intr.height_px):
            raise ExtrinsicsError(f"view {i + 1} is {view.image_size[0]}x{view.image_size[1]}, the intrinsics are "
                                  f"for {intr.width_px}x{intr.height_px}")
        if view.count < MIN_BOARD_CORNERS:
            raise ExtrinsicsError(f"view {i + 1}: {view.count} board corners seen (at least {MIN_BOARD_CORNERS}): "
                                  "the whole board must be in view, not covered, well lit")
        p = _transform(np.asarray(T_board, dtype=float), corners_m[view.corner_ids])
        points.append(p)
        pixels.append(view.corners_px)
        per_view_points.append((p, view.corners_px, np.asarray(T_board, dtype=float)))
    all_points, all_pixels = np.vstack(points), np.vstack(pixels)
    planar = np.asarray(views[0][1], dtype=float) if len(views) == 1 else None
    T_base_to_camera = _pnp(all_points, all_pixels, intr, planar)
    errors = _reprojection_px(T_base_to_camera, all_points, all_pixels, intr)
    rms = float(np.sqrt(np.mean(errors ** 2)))
    T_camera_to_base = np.asarray(np.linalg.inv(T_base_to_camera), dtype=float)
    residual_mm, residual_deg = [], []
    for p, px, T_board in per_view_points:
        e = _reprojection_px(T_base_to_camera, p, px, intr)
        depth = _transform(T_base_to_camera, p)[:, 2]
        residual_mm.append(float(np.sqrt(np.mean((e * depth / intr.fx * 1000.0) ** 2))))
        if len(views) > 1:
            alone = np.linalg.inv(_pnp(p, px, intr, T_board))
            residual_deg.append(rotation_angle_deg(alone[:3, :3].T @ T_camera_to_base[:3, :3]))
        else:
            residual_deg.append(0.0)
    if rms > max_rms_px:
        raise ExtrinsicsError(f"the board's corners reproject {rms:.2f} px RMS (at most {max_rms_px:g}): check the "
                              "board's pose in the base frame, that it lies flat, and the intrinsics")
    sigma_mm, sigma_deg = _pose_sigma(T_base_to_camera, all_points, rms, intr)
    if sigma_mm > max_sigma_mm or sigma_deg > max_sigma_deg:
        raise ExtrinsicsError(f"the camera's pose is uncertain by {sigma_mm:.1f} mm and {sigma_deg:.2f}° (at most "
                              f"{max_sigma_mm:g} mm, {max_sigma_deg:g}°): use a larger board, bring it nearer the "
                              "camera, or add a view with the board in another place")
    return Extrinsics(T_camera_to_base, "board", rms, tuple(residual_mm), tuple(residual_deg), sigma_mm, sigma_deg)


def _average_rotation(rotations: list[FloatArray]) -> FloatArray:
    U, _, Vt = np.linalg.svd(sum(rotations))
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R


def extrinsics_hand_eye(T_gripper_to_base: list[FloatArray], T_marker_to_camera: list[FloatArray],
                        max_mm: float = MAX_HAND_EYE_MM, max_deg: float = MAX_HAND_EYE_DEG) -> Extrinsics:
    """T_camera_to_base of a fixed camera from a marker on the gripper: at each arm pose the
    gripper's pose (from the arm's kinematics) and the marker's pose in the camera (from its
    corners, :func:`board_pose_in_camera`). ExtrinsicsError when the poses are too few, too alike, or do
    not agree."""
    import cv2

    n = len(T_gripper_to_base)
    if n != len(T_marker_to_camera):
        raise ExtrinsicsError(f"{n} arm poses and {len(T_marker_to_camera)} marker poses")
    if n < MIN_HAND_EYE_POSES:
        raise ExtrinsicsError(f"{n} arm poses with the marker seen (at least {MIN_HAND_EYE_POSES}): go on with "
                              "the prompted poses")
    Rg = [np.asarray(T, dtype=float)[:3, :3] for T in T_gripper_to_base]
    axes = []
    for i in range(1, n):
        rvec = cv2.Rodrigues(Rg[0].T @ Rg[i])[0].reshape(3)
        if np.linalg.norm(rvec) > math.radians(MIN_HAND_EYE_ROTATION_DEG):
            axes.append(rvec / np.linalg.norm(rvec))
    spread = max((math.degrees(math.acos(min(abs(float(a @ b)), 1.0))) for i, a in enumerate(axes)
                  for b in axes[i + 1:]), default=0.0)
    if spread < 30.0:
        raise ExtrinsicsError(f"the gripper turned about fewer than two axes by {MIN_HAND_EYE_ROTATION_DEG:g}° or "
                              "more: the fit needs poses that turn the wrist both ways")
    # eye-to-hand: the base→gripper motions with the target→camera poses give camera→base
    T_b2g = [np.linalg.inv(np.asarray(T, dtype=float)) for T in T_gripper_to_base]
    R_cam, t_cam = cv2.calibrateHandEye([T[:3, :3] for T in T_b2g], [T[:3, 3] for T in T_b2g],
                                        [np.asarray(T, dtype=float)[:3, :3] for T in T_marker_to_camera],
                                        [np.asarray(T, dtype=float)[:3, 3] for T in T_marker_to_camera],
                                        method=cv2.CALIB_HAND_EYE_PARK)
    T_camera_to_base = np.eye(4)
    T_camera_to_base[:3, :3], T_camera_to_base[:3, 3] = R_cam, np.asarray(t_cam).reshape(3)
    # the marker on the gripper, averaged over the poses, and how each pose departs from it
    in_gripper = [b2g @ T_camera_to_base @ np.asarray(m, dtype=float) for b2g, m in zip(T_b2g, T_marker_to_camera,
                                                                                          strict=True)]
    T_marker_to_gripper = np.eye(4)
    T_marker_to_gripper[:3, :3] = _average_rotation([T[:3, :3] for T in in_gripper])
    T_marker_to_gripper[:3, 3] = np.mean([T[:3, 3] for T in in_gripper], axis=0)
    residual_mm, residual_deg = [], []
    for T_g, T_m in zip(T_gripper_to_base, T_marker_to_camera, strict=True):
        predicted = np.linalg.inv(T_camera_to_base) @ np.asarray(T_g, dtype=float) @ T_marker_to_gripper
        residual_mm.append(1000.0 * float(np.linalg.norm(predicted[:3, 3] - np.asarray(T_m)[:3, 3])))
        residual_deg.append(rotation_angle_deg(predicted[:3, :3].T @ np.asarray(T_m)[:3, :3]))
    if max(residual_mm) > max_mm or max(residual_deg) > max_deg:
        worst = int(np.argmax(residual_mm))
        raise ExtrinsicsError(f"the poses disagree by up to {max(residual_mm):.1f} mm and {max(residual_deg):.2f}° "
                              f"(at most {max_mm:g} mm, {max_deg:g}°; worst: pose {worst + 1}): check that the marker "
                              "is fixed firmly to the gripper and the arm stood still when it was seen")
    return Extrinsics(T_camera_to_base, "hand-eye", 0.0, tuple(residual_mm), tuple(residual_deg),
                      T_marker_to_gripper=T_marker_to_gripper)
