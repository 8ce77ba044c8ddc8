"""Robot profiles: everything handteach needs to know about one arm, read from its folder.

A profile is ``robots/<name>/profile.toml`` beside the arm's URDF. Adding an arm means
adding a folder; no code knows a robot by name.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from handteach.paths import robots_dir

FloatArray = NDArray[np.float64]


class ProfileError(ValueError):
    """A robot profile is missing or inconsistent."""


@dataclass(frozen=True)
class GripperProfile:
    joints: tuple[str, ...]
    # gripper opening [m] = width_per_joint * finger joint value
    width_per_joint: float
    open_width_m: float
    closed_width_m: float
    # squeeze force per finger [N]: what holds an object without crushing it
    force_n: float
    speed_m_s: float

    def travel_time_s(self) -> float:
        """Time for a full open ↔ close stroke at the gripper's speed, plus a settling margin."""
        return (self.open_width_m - self.closed_width_m) / self.width_per_joint / self.speed_m_s + 0.2

    def joint_value(self, width_m: float) -> float:
        return float(np.clip(width_m, self.closed_width_m, self.open_width_m)) / self.width_per_joint


@dataclass(frozen=True)
class RobotProfile:
    name: str
    display_name: str
    folder: Path
    urdf_path: Path
    # directory that "package://" mesh paths resolve against
    package_dir: Path
    base_frame: str
    ee_frame: str
    default_scene: str
    arm_joints: tuple[str, ...]
    lower_rad: FloatArray
    upper_rad: FloatArray
    velocity_rad_s: FloatArray
    acceleration_rad_s2: FloatArray
    home_rad: FloatArray
    sleep_rad: FloatArray
    gripper: GripperProfile
    ros: dict[str, str] = field(default_factory=dict)

    @property
    def dof(self) -> int:
        return len(self.arm_joints)

    def within_limits(self, q: FloatArray, tol: float = 1e-9) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower_rad - tol) and np.all(q <= self.upper_rad + tol))

    def clip(self, q: FloatArray) -> FloatArray:
        return np.clip(np.asarray(q, dtype=float), self.lower_rad, self.upper_rad)


def available_robots() -> list[str]:
    return sorted(p.parent.name for p in robots_dir().glob("*/profile.toml"))


def _resolve_urdf(folder: Path, spec: str) -> tuple[Path, Path]:
    if spec.startswith("pybullet_data:"):
        import pybullet_data  # only for arms whose model ships with PyBullet

        urdf = Path(pybullet_data.getDataPath()) / spec.removeprefix("pybullet_data:")
    else:
        urdf = folder / spec
    if not urdf.is_file():
        raise ProfileError(f"URDF not found: {urdf}")
    return urdf, urdf.parent


def _array(section: dict, key: str, n: int, robot: str) -> FloatArray:
    values = np.asarray(section.get(key, []), dtype=float)
    if values.shape != (n,):
        raise ProfileError(f"{robot}: arm.{key} needs {n} values, has {values.size}")
    return values


def load_profile(name_or_path: str | Path) -> RobotProfile:
    """Load ``robots/<name>/profile.toml`` (or a profile file given by path)."""
    path = Path(name_or_path)
    if not path.suffix:
        path = robots_dir() / str(name_or_path) / "profile.toml"
    if not path.is_file():
        raise ProfileError(f"no robot profile '{name_or_path}' (known: {', '.join(available_robots())})")
    try:
        with path.open("rb") as f:
            raw = tomllib.load(f)
        return _profile_from(raw, path)
    except ProfileError:
        raise
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
        missing = f"missing entry {exc}" if isinstance(exc, KeyError) else str(exc)
        raise ProfileError(f"{path}: not a valid robot profile ({missing})") from exc


def _profile_from(raw: dict, path: Path) -> RobotProfile:
    name = raw.get("name", path.parent.name)
    arm = raw["arm"]
    joints = tuple(arm["joints"])
    n = len(joints)
    urdf, package_dir = _resolve_urdf(path.parent, raw["urdf"])
    lower = _array(arm, "lower_rad", n, name)
    upper = _array(arm, "upper_rad", n, name)
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ProfileError(f"{name}: joint limits must be finite numbers")
    if np.any(lower >= upper):
        raise ProfileError(f"{name}: every lower limit must be below its upper limit")
    velocity = _array(arm, "velocity_rad_s", n, name)
    acceleration = _array(arm, "acceleration_rad_s2", n, name)
    for label, values in (("velocity_rad_s", velocity), ("acceleration_rad_s2", acceleration)):
        if not np.all(np.isfinite(values) & (values > 0)):
            raise ProfileError(f"{name}: arm.{label} must be positive finite numbers")
    home = _array(arm, "home_rad", n, name)
    sleep = _array(arm, "sleep_rad", n, name)
    for label, pose in (("home", home), ("sleep", sleep)):
        if np.any(pose < lower) or np.any(pose > upper):
            raise ProfileError(f"{name}: {label} pose lies outside the joint limits")
    g = raw["gripper"]
    gripper = GripperProfile(
        joints=tuple(g["joints"]),
        width_per_joint=float(g.get("width_per_joint", 2.0)),
        open_width_m=float(g["open_width_m"]),
        closed_width_m=float(g["closed_width_m"]),
        force_n=float(g.get("force_n", 10.0)),
        speed_m_s=float(g.get("speed_m_s", 0.1)),
    )
    return RobotProfile(
        name=name,
        display_name=raw.get("display_name", name),
        folder=path.parent,
        urdf_path=urdf,
        package_dir=package_dir,
        base_frame=raw["base_frame"],
        ee_frame=raw["ee_frame"],
        default_scene=raw.get("default_scene", "table"),
        arm_joints=joints,
        lower_rad=lower,
        upper_rad=upper,
        velocity_rad_s=velocity,
        acceleration_rad_s2=acceleration,
        home_rad=home,
        sleep_rad=sleep,
        gripper=gripper,
        # tables under [ros] (message texts) are read by the ROS backend itself
        ros={k: str(v) for k, v in raw.get("ros", {}).items() if not isinstance(v, dict)},
    )
