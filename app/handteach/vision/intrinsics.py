"""A camera's intrinsics from views of a ChArUco board: collecting views, checking them, the fit.

The operator shows the board at varied poses; each view is kept or turned away at once with
the reason (too few corners, the same pose as a kept view), and the collection says how much
of the image the corners have covered and how far the board has been tilted. The fit is
OpenCV's ``calibrateCamera`` over the views' corners (pinhole, radial k1 k2 and tangential
p1 p2; k3 fixed: a handful of views cannot tell it from k1 and k2). It is refused, with what
to do, when the set is poor: too few views, too little tilt (a board held flat to the camera
cannot tell the focal length from the distance), too little of the image covered, or a
reprojection error above the limit (per view too: the views to show again are named).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from handteach.vision.charuco import BoardSpec, BoardView

FloatArray = NDArray[np.float64]

MIN_CORNERS_PER_VIEW = 8        # fewer: the view's own pose is poorly fixed
MIN_VIEWS = 10
MIN_TILT_DEG = 20.0             # a view counts as tilted beyond this (board normal against the optical axis)
MIN_TILTED_VIEWS = 4
MIN_TILT_AXIS_SPREAD_DEG = 40.0  # tilted about at least two axes this far apart
COVERAGE_GRID = (4, 3)          # cells across and down the image
MIN_COVERAGE = 0.6              # fraction of cells a corner has fallen in
MAX_RMS_PX = 0.8                # over all views
MAX_VIEW_RMS_PX = 1.5           # any one view
SAME_POSE_PX = 12.0             # a view whose corners moved less than this (median) is the same pose


class IntrinsicsError(ValueError):
    """The views do not give trustworthy intrinsics; the message says why and what to do."""


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera with lens distortion (OpenCV's model), and how well it was fitted."""

    width_px: int
    height_px: int
    K: FloatArray                       # (3, 3)
    dist: FloatArray                    # (5,) k1 k2 p1 p2 k3
    rms_px: float = 0.0
    per_view_rms_px: tuple[float, ...] = ()
    per_view_tilt_deg: tuple[float, ...] = ()

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])


@dataclass(frozen=True)
class ViewVerdict:
    kept: bool
    reason: str = ""                    # why it was turned away
    tilt_deg: float | None = None       # the estimated tilt of a kept view (from a guessed focal length)


def rotation_angle_deg(R: FloatArray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def tilt_of(R_board_to_camera: FloatArray) -> tuple[float, float]:
    """The board's tilt against the image plane [deg] and the direction of its tilt axis in the
    image [deg, 0–180] (the axis the board was turned about)."""
    normal = np.asarray(R_board_to_camera, dtype=float)[:, 2]
    tilt = math.degrees(math.acos(float(np.clip(abs(normal[2]), 0.0, 1.0))))
    axis = np.cross(np.array([0.0, 0.0, 1.0]), normal * np.sign(normal[2] or 1.0))   # in the image plane
    direction = math.degrees(math.atan2(axis[1], axis[0])) % 180.0
    return tilt, direction


def guessed_K(width_px: int, height_px: int) -> FloatArray:
    """A typical webcam's K (about 60° across) for feedback before any fit."""
    f = 0.5 * width_px / math.tan(math.radians(30.0))
    return np.array([[f, 0.0, (width_px - 1) / 2.0], [0.0, f, (height_px - 1) / 2.0], [0.0, 0.0, 1.0]])


def _view_pose(spec: BoardSpec, view: BoardView, K: FloatArray, dist: FloatArray | None = None
               ) -> tuple[FloatArray, FloatArray] | None:
    import cv2

    ok, rvec, tvec = cv2.solvePnP(spec.corners_m()[view.corner_ids], view.corners_px, K, dist,
                                  flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    return np.asarray(cv2.Rodrigues(rvec)[0], dtype=float), np.asarray(tvec, dtype=float).reshape(3)


@dataclass
class ViewCollection:
    """The views kept so far, with coverage and tilt feedback."""

    spec: BoardSpec
    image_size: tuple[int, int]                       # (width, height)
    views: list[BoardView] = field(default_factory=list)

    def offer(self, view: BoardView) -> ViewVerdict:
        """Keep the view, or say why not."""
        if view.image_size != self.image_size:
            return ViewVerdict(False, f"the image is {view.image_size[0]}x{view.image_size[1]}, the others "
                                      f"{self.image_size[0]}x{self.image_size[1]}")
        if view.count < MIN_CORNERS_PER_VIEW:
            return ViewVerdict(False, f"only {view.count} board corners seen (at least {MIN_CORNERS_PER_VIEW}): "
                                      "bring the whole board into view, closer or better lit")

        if self.spec.board().checkCharucoCornersCollinear(view.corner_ids.reshape(-1, 1)):
            return ViewVerdict(False, "the corners seen lie on one line: show more of the board")
        for i, kept in enumerate(self.views):
            common, a, b = np.intersect1d(kept.corner_ids, view.corner_ids, return_indices=True)
            if len(common) >= 0.8 * min(kept.count, view.count):
                moved = float(np.median(np.linalg.norm(kept.corners_px[a] - view.corners_px[b], axis=1)))
                if moved < SAME_POSE_PX:
                    return ViewVerdict(False, f"the same pose as view {i + 1}: move or tilt the board")
        self.views.append(view)
        pose = _view_pose(self.spec, view, guessed_K(*self.image_size))
        return ViewVerdict(True, tilt_deg=None if pose is None else tilt_of(pose[0])[0])

    def remove(self, index: int) -> None:
        del self.views[index]

    def coverage(self) -> float:
        """Fraction of the image's cells (COVERAGE_GRID) a kept corner has fallen in."""
        return float(self.coverage_cells().mean())

    def coverage_cells(self) -> NDArray[np.bool_]:
        """(rows, cols) which cells of the image the kept corners have reached."""
        cols, rows = COVERAGE_GRID
        cells = np.zeros((rows, cols), dtype=bool)
        w, h = self.image_size
        for view in self.views:
            c = np.clip((view.corners_px[:, 0] / w * cols).astype(int), 0, cols - 1)
            r = np.clip((view.corners_px[:, 1] / h * rows).astype(int), 0, rows - 1)
            cells[r, c] = True
        return cells

    def feedback(self) -> str:
        """One line for the operator: what the set still needs."""
        needs = []
        if len(self.views) < MIN_VIEWS:
            needs.append(f"{MIN_VIEWS - len(self.views)} more views")
        coverage = self.coverage()
        if coverage < MIN_COVERAGE:
            needs.append(f"the corners of the image (covered {coverage:.0%}, needs {MIN_COVERAGE:.0%})")
        tilts = [t for t in self._guessed_tilts() if t[0] >= MIN_TILT_DEG]
        if len(tilts) < MIN_TILTED_VIEWS:
            needs.append(f"{MIN_TILTED_VIEWS - len(tilts)} more views tilted by {MIN_TILT_DEG:.0f}° or more")
        elif _axis_spread([d for _, d in tilts]) < MIN_TILT_AXIS_SPREAD_DEG:
            needs.append("tilts about another axis (turn the board left-right as well as up-down)")
        return "ready to calibrate" if not needs else "needs " + "; ".join(needs)

    def _guessed_tilts(self) -> list[tuple[float, float]]:
        K = guessed_K(*self.image_size)
        out = []
        for view in self.views:
            pose = _view_pose(self.spec, view, K)
            if pose is not None:
                out.append(tilt_of(pose[0]))
        return out


def _axis_spread(directions_deg: list[float]) -> float:
    """The largest angle between two tilt axes (axes: modulo 180°)."""
    spread = 0.0
    for i, a in enumerate(directions_deg):
        for b in directions_deg[i + 1:]:
            d = abs(a - b) % 180.0
            spread = max(spread, min(d, 180.0 - d))
    return spread


def calibrate_intrinsics(collection: ViewCollection, max_rms_px: float = MAX_RMS_PX,
                         max_view_rms_px: float = MAX_VIEW_RMS_PX, zero_tangent: bool = True) -> Intrinsics:
    """OpenCV's calibration of the kept views; IntrinsicsError when the set is poor (with what to do)."""
    import cv2

    views = collection.views
    if len(views) < MIN_VIEWS:
        raise IntrinsicsError(f"{len(views)} views (at least {MIN_VIEWS}): show the board at more poses")
    coverage = collection.coverage()
    if coverage < MIN_COVERAGE:
        raise IntrinsicsError(f"the corners covered {coverage:.0%} of the image (at least {MIN_COVERAGE:.0%}): "
                              "show the board near the image's edges and corners too")
    spec = collection.spec
    corners_m = spec.corners_m()
    object_points = [corners_m[v.corner_ids].astype(np.float32) for v in views]
    image_points = [v.corners_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    w, h = collection.image_size
    flags = cv2.CALIB_FIX_K3 | (cv2.CALIB_ZERO_TANGENT_DIST if zero_tangent else 0)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(object_points, image_points, (w, h), None, None, flags=flags)
    tilts = [tilt_of(np.asarray(cv2.Rodrigues(r)[0], dtype=float)) for r in rvecs]
    tilted = [d for t, d in tilts if t >= MIN_TILT_DEG]
    if len(tilted) < MIN_TILTED_VIEWS or _axis_spread(tilted) < MIN_TILT_AXIS_SPREAD_DEG:
        raise IntrinsicsError(
            f"{len(tilted)} views tilted by {MIN_TILT_DEG:.0f}° or more (at least {MIN_TILTED_VIEWS}, about two "
            f"axes): a board held flat to the camera cannot tell the focal length from the distance; tilt it "
            "up-down and left-right by 20–45°")
    per_view = []
    for obj, img, r, t in zip(object_points, image_points, rvecs, tvecs, strict=True):
        projected, _ = cv2.projectPoints(obj, r, t, K, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((projected - img) ** 2, axis=2)))))
    bad = [i + 1 for i, e in enumerate(per_view) if e > max_view_rms_px]
    if bad:
        raise IntrinsicsError(f"views {', '.join(map(str, bad))} reproject worse than {max_view_rms_px:g} px "
                              f"(worst {max(per_view):.2f} px): remove them (a blurred or moving board) and show "
                              "the board again")
    if rms > max_rms_px:
        raise IntrinsicsError(f"reprojection error {rms:.2f} px RMS (at most {max_rms_px:g} px): hold the board "
                              "still, flat (not bent) and well lit, and check the board spec matches the print")
    return Intrinsics(w, h, np.asarray(K, dtype=float), np.asarray(dist, dtype=float).reshape(-1)[:5], float(rms),
                      tuple(per_view), tuple(t for t, _ in tilts))
