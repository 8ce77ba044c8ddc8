"""Camera → workspace calibration: prompted points, steady-hand capture, the fits, profiles.

The operator holds the hand still at prompted arm poses that span the workspace. Each
capture pairs the hand's features (palm centre, prof, and the wrist in the camera frame
when it can be estimated) with the prompted joint pose and its end-effector position.
From the pairs come:

- the Seed-B joint ranges: one straight line per joint (centre x → waist, prof → shoulder,
  centre y → elbow), written as a :class:`SeedBConfig` whose hand ranges end where the line
  reaches the joint limits (so the mapping clips exactly at the limits);
- the Cartesian transform and scale of the retargeting mode (the operator's hand space), by
  :func:`handteach.mapping.workspace.fit_similarity`, from the wrist's 3D place at the
  hand-space prompts (:func:`hand_space_prompts`): an open hand held with its wrist where the
  gripper is, at poses spread in 3D around home. The joint prompts are corners of a joint
  box, whose gripper places are no similarity's image of a comfortable hand volume.

Degenerate input is refused with a :class:`CalibrationError` whose message says what to do.
No Qt here: the wizard, the tests and a console tool share it.
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.hand.features import HandFeatures
from handteach.mapping.seed_b import SeedBConfig
from handteach.mapping.workspace import CalibrationError, SimilarityFit, WorkspaceTransform, fit_similarity
from handteach.paths import user_data_path
from handteach.robot.profile import RobotProfile

FloatArray = NDArray[np.float64]

__all__ = ["CalibrationError", "CalibrationPoint", "CalibrationPrompt", "CalibrationProfile", "JointFit",
           "SteadyCapture", "calibration_prompts", "default_prompts", "fit_seed_b", "fit_calibration",
           "hand_space_prompts", "seed_b_joint_indices"]

# the joints the Seed-B mapping drives, and the hand feature that drives each
SEED_B_AXES = (("waist", "center_x"), ("shoulder", "prof"), ("elbow", "center_y"))
MAX_JOINT_RMS_RAD = 0.2        # a worse straight-line fit means the operator did not follow the prompts
MAX_CARTESIAN_RMS_M = 0.03
MIN_SPREAD = {"center_x": 60.0, "center_y": 45.0, "prof": 12.0}   # [px] per feature, over all points
MIN_SEPARATION_PX = 25.0       # two captures closer than this (in centre and prof) are the same place
MIN_SEPARATION_M = 0.02        # two hand-space captures whose wrists are closer are the same place
HAND_SPACE_SPREAD = 0.2        # the hand-space poses reach this fraction of each joint's range from home


@dataclass(frozen=True)
class CalibrationPrompt:
    """One place to hold the hand: the arm pose it stands for, and words for the operator."""

    q_rad: FloatArray
    text: str
    hand_space: bool = False          # for the Cartesian fit: the wrist is held where the gripper is


@dataclass(frozen=True)
class CalibrationPoint:
    prompt: CalibrationPrompt
    center_px: FloatArray                 # (2,) palm centre, averaged over the steady second
    prof_px: float
    image_size: tuple[int, int]
    wrist_cam_m: FloatArray | None = None   # (3,) from the hand pose estimate, if it had one
    ee_base_m: FloatArray | None = None     # (3,) the prompted pose's end effector

    def feature(self, name: str) -> float:
        return {"center_x": float(self.center_px[0]), "center_y": float(self.center_px[1]),
                "prof": float(self.prof_px)}[name]


def default_prompts(profile: RobotProfile, spread: float = 0.45) -> list[CalibrationPrompt]:
    """A centre pose and six corners of a box in (waist, shoulder, elbow) around home.

    ``spread`` is the fraction of each joint's range (from home towards its limits) the
    corners reach: wide enough to fit a line, inside what a hand comfortably covers.
    """
    if profile.dof < 3:
        raise CalibrationError(f"{profile.display_name} has too few joints for the Seed-B calibration")
    home = profile.home_rad.copy()
    lo, hi = profile.lower_rad, profile.upper_rad

    def offset(j: int, sign: int) -> float:
        span = (hi[j] - home[j]) if sign > 0 else (home[j] - lo[j])
        # waist: a quarter turn either way is plenty for a bench workspace
        span = min(span, math.pi / 2) if j == 0 else span
        return float(home[j] + sign * spread * span)

    words = {0: ("left in the picture", "right in the picture"), 1: ("near the camera", "far from the camera"),
             2: ("high", "low")}
    corners = [(+1, +1, +1), (-1, +1, -1), (+1, -1, -1), (-1, -1, +1), (+1, +1, -1), (-1, -1, -1)]
    prompts = [CalibrationPrompt(home.copy(), "in the middle of your workspace")]
    for waist_s, shoulder_s, elbow_s in corners:
        q = home.copy()
        # Seed B: hand left in the image → waist +, nearer → shoulder +, higher → elbow +
        q[0] = offset(0, waist_s)
        q[1] = offset(1, shoulder_s)
        q[2] = offset(2, elbow_s)
        text = ", ".join((words[0][0 if waist_s > 0 else 1], words[1][0 if shoulder_s > 0 else 1],
                          words[2][0 if elbow_s > 0 else 1]))
        prompts.append(CalibrationPrompt(q, text))
    return prompts


def hand_space_prompts(profile: RobotProfile, spread: float = HAND_SPACE_SPREAD) -> list[CalibrationPrompt]:
    """Seven poses whose grippers spread in 3D around home's, for the Cartesian fit: the
    operator holds an open hand with the wrist where the gripper is (a smaller box than the
    joint prompts': the hand must stay in the camera's view at every one)."""
    if profile.dof < 3:
        raise CalibrationError(f"{profile.display_name} has too few joints for the Cartesian calibration")
    home, lo, hi = profile.home_rad, profile.lower_rad, profile.upper_rad
    indices = seed_b_joint_indices(profile)
    # home, then corners of the (waist, shoulder, elbow) box that are not on one plane
    signs = [(0, 0, 0), (+1, +1, -1), (-1, +1, +1), (+1, -1, +1), (-1, -1, -1), (+1, 0, +1), (-1, 0, -1)]
    prompts = []
    for k, sign in enumerate(signs, start=1):
        q = home.copy()
        for axis, (j, s) in enumerate(zip(indices, sign, strict=True)):
            span = (hi[j] - home[j]) if s > 0 else (home[j] - lo[j])
            span = min(span, math.pi / 2) if axis == 0 else span
            q[j] = home[j] + s * spread * span
        prompts.append(CalibrationPrompt(q, f"open and flat to the camera, the wrist where the gripper is "
                                            f"(3D point {k} of {len(signs)})", hand_space=True))
    return prompts


def calibration_prompts(profile: RobotProfile) -> list[CalibrationPrompt]:
    """Every prompt of a calibration: the joint prompts (Seed B's ranges), then the hand-space
    prompts (the Cartesian mapping)."""
    return default_prompts(profile) + hand_space_prompts(profile)


class SteadyCapture:
    """Auto-capture: the hand must stay within ``tolerance_px`` for ``hold_s`` seconds.

    ``update`` returns (status, seconds left, captured mean or None). Any loss of the hand
    or a move restarts the countdown.
    """

    def __init__(self, hold_s: float = 1.0, tolerance_px: float = 12.0) -> None:
        self.hold_s = hold_s
        self.tolerance_px = tolerance_px
        self._samples: deque[tuple[float, FloatArray, FloatArray | None]] = deque()

    def reset(self) -> None:
        self._samples.clear()

    def update(self, features: HandFeatures | None, now_s: float, wrist_cam_m: FloatArray | None = None
               ) -> tuple[str, float, tuple[FloatArray, FloatArray | None] | None]:
        if features is None:
            self.reset()
            return "no hand: bring your hand into the camera's view", self.hold_s, None
        x = np.array([features.center_px[0], features.center_px[1], features.prof_px], dtype=float)
        if self._samples and np.max(np.abs(x - self._samples[0][1])) > self.tolerance_px:
            self.reset()
        self._samples.append((now_s, x, None if wrist_cam_m is None else np.asarray(wrist_cam_m, dtype=float)))
        held_s = now_s - self._samples[0][0]
        if held_s < self.hold_s:
            return "hold still…", self.hold_s - held_s, None
        mean = np.mean([s[1] for s in self._samples], axis=0)
        wrists = [s[2] for s in self._samples if s[2] is not None]
        wrist = np.mean(wrists, axis=0) if len(wrists) == len(self._samples) else None
        self.reset()
        return "captured", 0.0, (mean, wrist)


def check_new_point(points: list[CalibrationPoint], candidate: CalibrationPoint) -> None:
    """Refuse a capture at (nearly) the same place as an earlier one of its kind (joint
    prompts in the picture; hand-space prompts by the wrist in 3D, where it was seen)."""
    for i, p in enumerate(points, start=1):
        if p.prompt.hand_space != candidate.prompt.hand_space:
            continue
        if candidate.prompt.hand_space and candidate.wrist_cam_m is not None and p.wrist_cam_m is not None:
            d_m = float(np.linalg.norm(candidate.wrist_cam_m - p.wrist_cam_m))
            if d_m < MIN_SEPARATION_M:
                raise CalibrationError(
                    f"this is where point {i} was captured ({d_m * 100:.1f} cm away): move your hand to the "
                    "new place the prompt shows, then hold it still")
            continue
        d = math.hypot(*(candidate.center_px - p.center_px))
        if d < MIN_SEPARATION_PX and abs(candidate.prof_px - p.prof_px) < MIN_SEPARATION_PX / 2:
            raise CalibrationError(
                f"this is where point {i} was captured ({d:.0f} px away): move your hand to the new "
                "place the prompt shows, then hold it still")


@dataclass(frozen=True)
class JointFit:
    config: SeedBConfig
    residuals_rad: FloatArray         # (N, 3) per point: |line - prompted| for waist, shoulder, elbow

    @property
    def per_point_rad(self) -> FloatArray:
        return np.asarray(np.sqrt(np.mean(self.residuals_rad ** 2, axis=1)))

    @property
    def rms_rad(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_rad ** 2)))


def _line_ends(a: float, b: float, q_lo: float, q_hi: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """Hand range (x at q_lo, x at q_hi) and joint range of the line q = a + b x."""
    return ((q_lo - a) / b, (q_hi - a) / b), (q_lo, q_hi)


def seed_b_joint_indices(profile: RobotProfile) -> list[int]:
    """Which arm joints are Seed B's waist, shoulder and elbow: the PX100's by name, other
    arms' the first three joints in order."""
    joint_index = {name: i for i, name in enumerate(profile.arm_joints)}
    return [joint_index.get(name, k) for k, (name, _) in enumerate(SEED_B_AXES)]


def fit_seed_b(points: list[CalibrationPoint], profile: RobotProfile,
               base: SeedBConfig | None = None) -> JointFit:
    """The Seed-B ranges that map the captured hand features onto the prompted joints."""
    if len(points) < 6:
        raise CalibrationError(f"{len(points)} points captured, 6 are needed: capture the remaining prompts")
    sizes = {p.image_size for p in points}
    if len(sizes) != 1:
        raise CalibrationError("the points come from different image sizes: capture them all with one camera")
    image_size = sizes.pop()
    indices = seed_b_joint_indices(profile)
    fitted: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {}
    residuals = np.zeros((len(points), 3))
    features = np.array([[p.feature(f) for _, f in SEED_B_AXES] for p in points])
    for k, (_, feature) in enumerate(SEED_B_AXES):
        spread = float(features[:, k].max() - features[:, k].min())
        if spread < MIN_SPREAD[feature]:
            what = {"center_x": "left and right", "center_y": "up and down", "prof": "nearer and farther"}[feature]
            raise CalibrationError(f"the hand hardly moved {what} ({spread:.0f} px over all points): "
                                   f"move it further {what} as the prompts ask")
    centred = features - features.mean(axis=0)
    sv = np.linalg.svd(centred / centred.std(axis=0), compute_uv=False)
    if sv[1] < 0.05 * sv[0]:
        raise CalibrationError("the hand positions lie on one line: follow the prompts — left/right, "
                               "near/far and high/low must all change between points")
    for k, ((joint, feature), j) in enumerate(zip(SEED_B_AXES, indices, strict=True)):
        x = features[:, k]
        q = np.array([p.prompt.q_rad[j] for p in points])
        b, a = np.polyfit(x, q, 1)
        if abs(b) < 1e-9:
            raise CalibrationError(f"{joint}: the hand's {feature} does not follow the prompts")
        residuals[:, k] = np.abs(a + b * x - q)
        fitted[feature] = _line_ends(float(a), float(b), float(profile.lower_rad[j]), float(profile.upper_rad[j]))
    seed = base or SeedBConfig()
    config = SeedBConfig(
        image_size=image_size,
        center_x_px=fitted["center_x"][0], waist_rad=fitted["center_x"][1],
        prof_px=fitted["prof"][0], shoulder_rad=fitted["prof"][1],
        center_y_px=fitted["center_y"][0], elbow_rad=fitted["center_y"][1],
        wrist_angle_rad=seed.wrist_angle_rad, pinch_threshold_px=seed.pinch_threshold_px,
        pinch_hysteresis=seed.pinch_hysteresis, pinch_threshold_ratio=seed.pinch_threshold_ratio,
    )
    fit = JointFit(config, residuals)
    if fit.rms_rad > MAX_JOINT_RMS_RAD:
        worst = int(np.argmax(fit.per_point_rad)) + 1
        raise CalibrationError(f"the fit is poor (RMS {fit.rms_rad:.2f} rad; worst: point {worst}): "
                               f"capture point {worst} again, following its prompt")
    return fit


@dataclass(frozen=True)
class CalibrationResult:
    joint: JointFit
    cartesian: SimilarityFit | None
    cartesian_note: str = ""          # why there is no Cartesian fit, if there is none


def joint_points(points: list[CalibrationPoint]) -> list[CalibrationPoint]:
    return [p for p in points if not p.prompt.hand_space]


def hand_space_points(points: list[CalibrationPoint]) -> list[CalibrationPoint]:
    """The points of the Cartesian fit: those of the hand-space prompts, or, in a calibration
    made without them, every point."""
    space = [p for p in points if p.prompt.hand_space]
    return space or list(points)


def fit_calibration(points: list[CalibrationPoint], profile: RobotProfile) -> CalibrationResult:
    """Both fits. The joint fit (from the joint prompts' points) must succeed; the Cartesian
    one (from the hand-space prompts' points) is skipped (with a note) when the wrist could
    not be located in 3D, or refused when its residuals are large."""
    joint = fit_seed_b(joint_points(points), profile)
    space = hand_space_points(points)
    wrists = [p.wrist_cam_m for p in space]
    ees = [p.ee_base_m for p in space]
    if any(w is None for w in wrists) or any(e is None for e in ees):
        return CalibrationResult(joint, None, "no 3D wrist estimate at every point: Cartesian mode keeps "
                                              "its present transform")
    try:
        cart = fit_similarity(np.array(wrists), np.array(ees))
    except CalibrationError as exc:
        return CalibrationResult(joint, None, f"Cartesian fit refused: {exc}")
    if cart.rms_m > MAX_CARTESIAN_RMS_M:
        return CalibrationResult(joint, None, f"Cartesian fit refused: residuals {cart.rms_m * 100:.1f} cm RMS — "
                                              "the wrist positions do not follow the gripper positions closely "
                                              "enough; Cartesian mode keeps its present transform")
    return CalibrationResult(joint, cart)


# -- profiles -----------------------------------------------------------------------------------
def calibrations_dir() -> Path:
    return user_data_path() / "calibrations"


def seed_b_to_json(c: SeedBConfig) -> dict[str, Any]:
    return dict(c.to_json())


def _config_from_json(raw: dict[str, Any]) -> SeedBConfig:
    def pair(key: str) -> tuple[float, float]:
        a, b = raw[key]
        return float(a), float(b)

    size = raw["image_size"]
    ratio = raw.get("pinch_threshold_ratio")
    return SeedBConfig(image_size=(int(size[0]), int(size[1])), center_x_px=pair("center_x_px"),
                       waist_rad=pair("waist_rad"), prof_px=pair("prof_px"), shoulder_rad=pair("shoulder_rad"),
                       center_y_px=pair("center_y_px"), elbow_rad=pair("elbow_rad"),
                       wrist_angle_rad=float(raw.get("wrist_angle_rad", 0.0)),
                       pinch_threshold_px=float(raw.get("pinch_threshold_px", 35.0)),
                       pinch_hysteresis=float(raw.get("pinch_hysteresis", 0.25)),
                       pinch_threshold_ratio=None if ratio is None else float(ratio))


@dataclass(frozen=True)
class CalibrationProfile:
    """A saved calibration: what the live loop needs, and how good the fit was."""

    name: str
    robot: str
    source: str
    seed_b: SeedBConfig
    workspace: WorkspaceTransform | None = None
    joint_rms_rad: float = 0.0
    cartesian_rms_m: float | None = None
    points: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"format": "handteach-calibration", "version": 1, "name": self.name, "robot": self.robot,
                "source": self.source, "seed_b": seed_b_to_json(self.seed_b),
                "workspace": self.workspace.to_dict() if self.workspace is not None else None,
                "joint_rms_rad": self.joint_rms_rad, "cartesian_rms_m": self.cartesian_rms_m,
                "points": self.points}

    @staticmethod
    def from_json(raw: dict[str, Any]) -> CalibrationProfile:
        if raw.get("format") != "handteach-calibration":
            raise CalibrationError("not a handteach calibration file")
        workspace = raw.get("workspace")
        return CalibrationProfile(
            name=str(raw["name"]), robot=str(raw["robot"]), source=str(raw.get("source", "")),
            seed_b=_config_from_json(raw["seed_b"]),
            workspace=WorkspaceTransform.from_dict(workspace) if workspace else None,
            joint_rms_rad=float(raw.get("joint_rms_rad", 0.0)),
            cartesian_rms_m=None if raw.get("cartesian_rms_m") is None else float(raw["cartesian_rms_m"]),
            points=list(raw.get("points", [])),
        )

    @staticmethod
    def from_result(name: str, robot: str, source: str, result: CalibrationResult,
                    points: list[CalibrationPoint]) -> CalibrationProfile:
        cart = result.cartesian
        space = [p for p in points if p.prompt.hand_space]
        space_residuals: list[float | None] = (
            [float(r) for r in cart.residuals_m] if cart is not None and space else [None] * len(space))
        return CalibrationProfile(
            name=name, robot=robot, source=source, seed_b=result.joint.config,
            workspace=cart.transform if cart is not None else None, joint_rms_rad=result.joint.rms_rad,
            cartesian_rms_m=cart.rms_m if cart is not None else None,
            points=[{"q_rad": p.prompt.q_rad.tolist(), "center_px": p.center_px.tolist(), "prof_px": p.prof_px,
                     "residual_rad": float(r)}
                    for p, r in zip(joint_points(points), result.joint.per_point_rad, strict=True)]
            + [{"q_rad": p.prompt.q_rad.tolist(), "hand_space": True, "center_px": p.center_px.tolist(),
                "prof_px": p.prof_px, "wrist_cam_m": None if p.wrist_cam_m is None else p.wrist_cam_m.tolist(),
                "residual_m": r} for p, r in zip(space, space_residuals, strict=True)],
        )


def check_profile_name(name: str) -> str:
    name = name.strip()
    if not name or len(name) > 80 or not all(ch.isalnum() or ch in " ._+-" for ch in name) or name[0] == ".":
        raise CalibrationError(f"'{name}' is not a usable name (letters, digits, space . _ + -)")
    return name


def save_profile(profile: CalibrationProfile, folder: Path | None = None) -> Path:
    """Write atomically (a crash leaves the old file or the new one, never half of one)."""
    folder = folder or calibrations_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{check_profile_name(profile.name)}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(profile.to_json(), indent=2))
    tmp.replace(path)
    return path


def load_profile_named(name: str, folder: Path | None = None) -> CalibrationProfile:
    path = (folder or calibrations_dir()) / f"{check_profile_name(name)}.json"
    if not path.is_file():
        raise CalibrationError(f"no calibration named '{name}'")
    try:
        return CalibrationProfile.from_json(json.loads(path.read_text()))
    except (ValueError, KeyError, TypeError) as exc:
        raise CalibrationError(f"calibration '{name}' is damaged: {exc}") from exc


def profile_names(folder: Path | None = None) -> list[str]:
    folder = folder or calibrations_dir()
    return sorted(p.stem for p in folder.glob("*.json")) if folder.is_dir() else []
