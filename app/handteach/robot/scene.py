"""Pick-and-place scenes: a table top, obstacles, graspable objects and a target area.

Scenes live in ``resources/scenes/<name>.toml``. Positions are in the robot base frame
[m] with z up and the table top at z = 0; box positions are box centres. A scene laid out
for some arms' reach names them (``robots = ["panda"]``); one without that list (an empty
table) fits every arm. ``scenes_for_robot`` lists the scenes an arm's window offers.

What a simulated camera sees is described here too: the table top's extent and colour
(``[table]``), textures on objects and the table (:mod:`handteach.robot.textures`) and the
cameras (``[[cameras]]``, :mod:`handteach.robot.scene_camera`). The physics ignores them.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from handteach.paths import scenes_dir
from handteach.robot.scene_camera import SceneCamera, SceneCameraError, parse_cameras
from handteach.robot.textures import Decal, TextureError, parse_object_textures, parse_table_textures

FloatArray = NDArray[np.float64]
Role = Literal["obstacle", "graspable", "target"]


@dataclass(frozen=True)
class SceneObject:
    name: str
    role: Role
    size_m: tuple[float, float, float]        # box edge lengths (target: disc radius in x)
    position_m: tuple[float, float, float]    # box centre in the base frame
    yaw_rad: float = 0.0
    mass_kg: float = 0.0                      # 0: fixed to the table
    friction: float = 0.6                     # Coulomb coefficient against the fingers
    color_rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)
    ros_pose_topic: str = ""                  # its geometry_msgs/PoseStamped topic over ROS; "" = the arm profile's
    textures: tuple[Decal, ...] = ()          # images and markers on its faces (drawn by the simulated camera)

    @property
    def half_extents_m(self) -> FloatArray:
        return 0.5 * np.asarray(self.size_m)

    def pose(self) -> FloatArray:
        """T_object_to_base."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = self.position_m
        return T


TABLE_KEYS = frozenset({"size_m", "center_m", "color_rgba", "textures"})


@dataclass(frozen=True)
class Table:
    """The table top as a camera sees it: a rectangle at z = 0 (the physics' ground is unbounded)."""

    size_m: tuple[float, float] = (2.0, 2.0)       # extent along x and y
    center_m: tuple[float, float] = (0.0, 0.0)     # its centre in the base frame
    color_rgba: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)   # the simulator's ground
    textures: tuple[Decal, ...] = ()


@dataclass(frozen=True)
class Scene:
    name: str
    description: str
    objects: tuple[SceneObject, ...]
    target_tolerance_m: float = 0.01          # Seed B: success within ±1 cm of the target
    # the arms it is laid out for (their reach, their gripper); empty: any arm
    robots: tuple[str, ...] = ()
    cameras: tuple[SceneCamera, ...] = ()     # the simulated cameras (the first is the default)
    table: Table = Table()
    source_path: Path | None = None           # the file it was read from (for messages)

    @property
    def file_name(self) -> str:
        return self.source_path.name if self.source_path is not None else f"scene {self.name}"

    def camera(self, name: str = "") -> SceneCamera:
        """The camera of that name; "" is the first. KeyError names the file and the cameras it has."""
        if not self.cameras:
            raise KeyError(f"{self.file_name} places no camera (add a [[cameras]] table)")
        if not name:
            return self.cameras[0]
        for camera in self.cameras:
            if camera.name == name:
                return camera
        raise KeyError(f"{self.file_name} has no camera {name!r} (cameras: "
                       f"{', '.join(c.name for c in self.cameras)})")

    def fits(self, robot: str) -> bool:
        """Whether the scene is meant for this arm (any arm when it names none)."""
        return not self.robots or robot in self.robots

    def get(self, name: str) -> SceneObject:
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(f"scene '{self.name}' has no object '{name}'")

    def by_role(self, role: Role) -> list[SceneObject]:
        return [o for o in self.objects if o.role == role]

    @property
    def graspables(self) -> list[SceneObject]:
        return self.by_role("graspable")

    @property
    def obstacles(self) -> list[SceneObject]:
        return self.by_role("obstacle")

    @property
    def target(self) -> SceneObject | None:
        targets = self.by_role("target")
        return targets[0] if targets else None


def available_scenes() -> list[str]:
    return sorted(p.stem for p in scenes_dir().glob("*.toml"))


def scenes_for_robot(robot: str, default_scene: str) -> dict[str, Scene]:
    """The scenes that fit an arm, keyed by the name that loads them: its default scene first
    (whatever it names), then the others that fit it, by name. A file that does not load is
    left out."""
    scenes: dict[str, Scene] = {}
    for name in [default_scene, *(n for n in available_scenes() if n != default_scene)]:
        try:
            scene = load_scene(name)
        except (OSError, ValueError, KeyError):   # a broken or missing file offers nothing
            continue
        if name == default_scene or scene.fits(robot):
            scenes[name] = scene
    return scenes


def _triple(raw: dict, key: str, path: Path) -> tuple[float, float, float]:
    values = tuple(float(v) for v in raw.get(key, ()))
    if len(values) != 3 or not all(np.isfinite(values)):
        raise ValueError(f"{path.name}: object {raw.get('name')} needs three finite numbers in {key}")
    return values[0], values[1], values[2]


def load_scene(name_or_path: str | Path) -> Scene:
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = scenes_dir() / f"{name_or_path}.toml"
    if not path.is_file():
        raise FileNotFoundError(f"no scene '{name_or_path}' (known: {', '.join(available_scenes())})")
    with path.open("rb") as f:
        raw = tomllib.load(f)
    try:
        return _scene_from(raw, path)
    except (SceneCameraError, TextureError):
        raise
    except (TypeError, AttributeError) as exc:   # a field of the wrong kind (a number for a table...)
        raise ValueError(f"{path.name}: {exc}") from exc


def _table(raw: object, path: Path) -> Table:
    if raw is None:
        return Table()
    where = f"{path.name}: table"
    if not isinstance(raw, dict):
        raise ValueError(f"{where} must be a table ([table])")
    unknown = sorted(set(raw) - TABLE_KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown field {', '.join(unknown)} (fields: {', '.join(sorted(TABLE_KEYS))})")
    default = Table()
    size = tuple(float(v) for v in raw.get("size_m", default.size_m))
    center = tuple(float(v) for v in raw.get("center_m", default.center_m))
    color = tuple(float(v) for v in raw.get("color_rgba", default.color_rgba))
    if len(size) != 2 or not all(np.isfinite(size)) or min(size) <= 0:
        raise ValueError(f"{where}: size_m needs two positive lengths [x, y], has {raw.get('size_m')!r}")
    if len(center) != 2 or not all(np.isfinite(center)):
        raise ValueError(f"{where}: center_m needs [x, y], has {raw.get('center_m')!r}")
    if len(color) != 4 or not all(0.0 <= c <= 1.0 for c in color):
        raise ValueError(f"{where}: color_rgba needs four numbers from 0 to 1, has {raw.get('color_rgba')!r}")
    return Table(size, center, color,  # type: ignore[arg-type]
                 parse_table_textures(raw.get("textures"), path.name, path.parent))


def _scene_from(raw: dict, path: Path) -> Scene:
    objects = []
    for o in raw.get("objects", []):
        role = o.get("role", "obstacle")
        if role not in ("obstacle", "graspable", "target"):
            raise ValueError(f"{path.name}: object {o.get('name')} has unknown role '{role}'")
        size, position = _triple(o, "size_m", path), _triple(o, "position_m", path)
        if role == "target" and o.get("textures"):
            raise TextureError(f"{path.name}: object {o.get('name')!r}: a target is a disc on the table; "
                               "put its texture on the table ([[table.textures]])")
        if min(size) <= 0:
            raise ValueError(f"{path.name}: object {o.get('name')} needs positive sizes, has {size}")
        objects.append(
            SceneObject(
                name=o["name"],
                role=role,
                size_m=size,
                position_m=position,
                yaw_rad=float(o.get("yaw_rad", 0.0)),
                mass_kg=float(o.get("mass_kg", 0.0)),
                friction=float(o.get("friction", 0.6)),
                color_rgba=tuple(float(v) for v in o.get("color_rgba", (0.6, 0.6, 0.6, 1.0))),  # type: ignore[arg-type]
                ros_pose_topic=str(o.get("ros_pose_topic", "")),
                textures=parse_object_textures(o.get("textures"), str(o.get("name")), 0.5 * np.asarray(size),
                                               path.name, path.parent),
            )
        )
    return Scene(
        name=raw.get("name", path.stem),
        description=raw.get("description", ""),
        objects=tuple(objects),
        target_tolerance_m=float(raw.get("target_tolerance_m", 0.01)),
        robots=tuple(str(r) for r in raw.get("robots", ())),
        cameras=parse_cameras(raw.get("cameras"), path.name),
        table=_table(raw.get("table"), path),
        source_path=path.resolve(),
    )
