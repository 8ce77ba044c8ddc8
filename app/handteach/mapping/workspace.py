"""Camera → workspace: where the hand's motion goes in the robot's base frame, and the clutch.

``p_base = scale * R_cam_to_base @ p_cam + t_base`` maps a camera-frame point [m] into the
robot base frame (z up). The calibration wizard fits it from point pairs (``fit_similarity``).

The clutch makes the mapping relative: engaging anchors the hand's current pose to the
arm's current end-effector pose, so the first target after (re-)engaging is exactly where
the arm already is; from then on the end effector follows the hand's *motion*, scaled.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# Default: a camera facing the operator, as a webcam on the desk beside the arm. Hand to the
# camera's right (x) → robot's right (-y); hand down in the image (y) → down (-z);
# hand away from the camera (z) → robot forward (x).
R_DEFAULT_CAM_TO_BASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class CalibrationError(ValueError):
    """Calibration points that cannot determine a transform; the message says what to do."""


@dataclass(frozen=True)
class WorkspaceTransform:
    R_cam_to_base: FloatArray = field(default_factory=R_DEFAULT_CAM_TO_BASE.copy)
    t_base_m: FloatArray = field(default_factory=lambda: np.zeros(3))   # where the camera origin lands [m]
    scale: float = 1.0                                # robot metres per hand metre

    def __post_init__(self) -> None:
        R = np.asarray(self.R_cam_to_base, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)) or np.max(np.abs(R @ R.T - np.eye(3))) > 1e-6 \
                or np.linalg.det(R) < 0:
            raise ValueError("R_cam_to_base must be a proper rotation matrix")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError("motion scale must be a positive number")
        t = np.asarray(self.t_base_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(t)):
            raise ValueError("translation must be finite")
        object.__setattr__(self, "R_cam_to_base", R)
        object.__setattr__(self, "t_base_m", t)

    def apply(self, p_cam_m: FloatArray) -> FloatArray:
        """Point(s) (..., 3) from camera to base frame."""
        return np.asarray(self.scale * (np.asarray(p_cam_m, dtype=float) @ self.R_cam_to_base.T) + self.t_base_m)

    def rotate(self, R_in_cam: FloatArray) -> FloatArray:
        """An orientation given in the camera frame, expressed in the base frame."""
        return np.asarray(self.R_cam_to_base @ R_in_cam)

    def to_dict(self) -> dict[str, list[float] | float | list[list[float]]]:
        return {"R_cam_to_base": self.R_cam_to_base.tolist(), "t_base_m": self.t_base_m.tolist(),
                "scale": float(self.scale)}

    @staticmethod
    def from_dict(raw: dict) -> WorkspaceTransform:
        return WorkspaceTransform(np.asarray(raw["R_cam_to_base"], dtype=float),
                                  np.asarray(raw["t_base_m"], dtype=float), float(raw["scale"]))


@dataclass(frozen=True)
class SimilarityFit:
    transform: WorkspaceTransform
    residuals_m: FloatArray           # (N,) |mapped camera point - workspace point| per pair [m]

    @property
    def rms_m(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_m ** 2)))


def fit_similarity(points_cam_m: FloatArray, points_base_m: FloatArray, min_spread_m: float = 0.05,
                   fixed_scale: float | None = None) -> SimilarityFit:
    """Least-squares similarity transform (Umeyama 1991) taking camera points onto base points.

    Refuses input that cannot determine it: fewer than 3 pairs, points bunched within
    ``min_spread_m``, or all on one line (a rotation about that line stays free).
    ``fixed_scale`` fits rotation and translation only (motion scale set by the user).
    """
    P = np.asarray(points_cam_m, dtype=float)
    Q = np.asarray(points_base_m, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape != Q.shape:
        raise CalibrationError(f"need matching (N, 3) point lists, got {P.shape} and {Q.shape}")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Q))):
        raise CalibrationError("a calibration point is not finite (hand lost?): record that point again")
    n = P.shape[0]
    if n < 3:
        raise CalibrationError(f"{n} point pair(s) recorded, at least 3 are needed (4 or more recommended): "
                               "record more points")
    for label, X in (("hand", P), ("robot", Q)):
        centred = X - X.mean(axis=0)
        spread = float(np.sqrt(np.max(np.sum(centred ** 2, axis=1))))
        if spread < min_spread_m:
            raise CalibrationError(
                f"the {label} points lie within {spread * 100:.1f} cm of each other: spread them at least "
                f"{min_spread_m * 100:.0f} cm apart")
        sv = np.linalg.svd(centred, compute_uv=False)
        if sv[1] < 0.05 * sv[0]:
            raise CalibrationError(
                f"the {label} points lie (nearly) on one line: add a point well off that line")
    mu_p, mu_q = P.mean(axis=0), Q.mean(axis=0)
    Pc, Qc = P - mu_p, Q - mu_q
    Sigma = Qc.T @ Pc / n
    U, D, Vt = np.linalg.svd(Sigma)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0  # a reflection fits better than any rotation: take the nearest rotation
    R = U @ S @ Vt
    if fixed_scale is not None:
        scale = float(fixed_scale)
    else:
        var_p = float(np.sum(Pc ** 2) / n)
        scale = float(np.trace(np.diag(D) @ S) / var_p)
    if not np.isfinite(scale) or scale <= 0:
        raise CalibrationError("the points give no positive scale: check that hand and robot points "
                               "were recorded in the same order")
    t = mu_q - scale * R @ mu_p
    transform = WorkspaceTransform(R, t, scale)
    residuals = np.linalg.norm(transform.apply(P) - Q, axis=1)
    return SimilarityFit(transform, residuals)


class Clutch:
    """Relative hand → end-effector mapping, re-anchored on every engage (no jumps)."""

    def __init__(self, transform: WorkspaceTransform | None = None) -> None:
        self.transform = transform or WorkspaceTransform()
        self._anchor: tuple[FloatArray, FloatArray, FloatArray] | None = None  # p_hand, R_hand, T_ee

    @property
    def engaged(self) -> bool:
        return self._anchor is not None

    def engage(self, p_hand_cam_m: FloatArray, R_hand_to_cam: FloatArray, T_ee_to_base: FloatArray) -> None:
        """Anchor the hand's current pose to the end effector's current pose."""
        p = np.asarray(p_hand_cam_m, dtype=float).reshape(3)
        R = np.asarray(R_hand_to_cam, dtype=float).reshape(3, 3)
        T = np.asarray(T_ee_to_base, dtype=float).reshape(4, 4)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R)) and np.all(np.isfinite(T))):
            raise ValueError("cannot engage the clutch on a non-finite pose")
        self._anchor = (p.copy(), R.copy(), T.copy())

    def disengage(self) -> None:
        self._anchor = None

    def target(self, p_hand_cam_m: FloatArray, R_hand_to_cam: FloatArray) -> FloatArray | None:
        """T_target_to_base for the hand's pose now; None while disengaged.

        Position: anchor + scale * R (p - p_anchor). Orientation: the hand's rotation since
        the anchor, expressed in the base frame, applied to the anchored end-effector pose.
        """
        if self._anchor is None:
            return None
        p0, R0, T_ee0 = self._anchor
        tf = self.transform
        T = np.eye(4)
        T[:3, 3] = T_ee0[:3, 3] + tf.scale * tf.R_cam_to_base @ (np.asarray(p_hand_cam_m, dtype=float) - p0)
        dR_cam = np.asarray(R_hand_to_cam, dtype=float) @ R0.T
        T[:3, :3] = tf.R_cam_to_base @ dR_cam @ tf.R_cam_to_base.T @ T_ee0[:3, :3]
        return T

    def map_point(self, p_cam_m: FloatArray) -> FloatArray:
        """Any camera-frame point (a fingertip) through the same mapping as the wrist."""
        p = np.asarray(p_cam_m, dtype=float)
        if self._anchor is None:
            return self.transform.apply(p)
        p0, _, T_ee0 = self._anchor
        tf = self.transform
        return np.asarray(T_ee0[:3, 3] + tf.scale * (p - p0) @ tf.R_cam_to_base.T)
